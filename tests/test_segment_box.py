"""The closed-form segment-to-box distance (``corridors._segment_box``) against dense sampling
of the segment: the nearest point is as near as any sample, and the stretch within a tolerance
of it holds exactly the samples within that tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from arm2air_opt.corridors._segment_box import near_stretch, nearest_on_segments

_SAMPLES = 20001


def _segments(seed: int, count: int = 300):
    """Random boxes and segments, a third of them running along a face (flat distance)."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-5.0, 0.0, (count, 3))
    hi = lo + rng.uniform(0.1, 5.0, (count, 3))
    p, q = rng.uniform(-10.0, 10.0, (count, 3)), rng.uniform(-10.0, 10.0, (count, 3))
    axis, along = rng.integers(0, 3, count), rng.random(count) < 1 / 3
    rows = np.flatnonzero(along)
    p[rows, axis[rows]] = q[rows, axis[rows]] = hi[rows, axis[rows]] + 0.01
    return p, q, lo, hi


def _sampled_distance(p, q, lo, hi):
    """(T, S) distances of S points evenly along each segment to its box."""
    t = np.linspace(0.0, 1.0, _SAMPLES)
    x = p[:, None, :] + t[None, :, None] * (q - p)[:, None, :]
    return t, np.linalg.norm(x - np.clip(x, lo[:, None, :], hi[:, None, :]), axis=2)


@pytest.mark.parametrize("seed", [0, 1])
def test_the_nearest_point_is_as_near_as_any_sample_and_on_the_segment(seed):
    p, q, lo, hi = _segments(seed)
    s, point = nearest_on_segments(p, q, lo, hi)
    assert np.all((s >= 0.0) & (s <= 1.0))
    np.testing.assert_allclose(point, p + s[:, None] * (q - p), atol=1e-12)
    dist = np.linalg.norm(point - np.clip(point, lo, hi), axis=1)
    _, sampled = _sampled_distance(p, q, lo, hi)
    assert np.all(dist <= sampled.min(axis=1) + 1e-12)


@pytest.mark.parametrize("seed", [2, 3])
def test_the_stretch_holds_exactly_the_points_within_the_tolerance(seed):
    p, q, lo, hi = _segments(seed)
    s, point = nearest_on_segments(p, q, lo, hi)
    dist = np.linalg.norm(point - np.clip(point, lo, hi), axis=1)
    tol = 0.02
    s_lo, s_hi = near_stretch(p, q, lo, hi, s, dist, tol)
    assert np.all((s_lo <= s) & (s <= s_hi))
    t, sampled = _sampled_distance(p, q, lo, hi)
    step = 1.0 / (_SAMPLES - 1)
    inside = (t[None, :] >= s_lo[:, None] + step) & (t[None, :] <= s_hi[:, None] - step)
    outside = (t[None, :] < s_lo[:, None] - step) | (t[None, :] > s_hi[:, None] + step)
    # within the stretch every sample is within the tolerance, beyond it none is (but at a rounding)
    assert np.all(sampled[inside] <= (dist[:, None] + tol + 1e-9).repeat(_SAMPLES, 1)[inside])
    assert np.all(sampled[outside] >= (dist[:, None] + tol - 1e-9).repeat(_SAMPLES, 1)[outside])


def test_a_segment_through_the_box_is_at_distance_zero_and_its_stretch_spans_the_crossing():
    p, q = np.array([[-2.0, 0.5, 0.5]]), np.array([[3.0, 0.5, 0.5]])
    lo, hi = np.zeros((1, 3)), np.ones((1, 3))
    s, point = nearest_on_segments(p, q, lo, hi)
    assert np.linalg.norm(point - np.clip(point, lo, hi)) == 0.0
    s_lo, s_hi = near_stretch(p, q, lo, hi, s, np.zeros(1), 0.0)
    np.testing.assert_allclose([s_lo[0], s_hi[0]], [0.4, 0.6], atol=1e-12)


def test_a_run_along_a_face_is_nearest_over_the_face_and_its_stretch_is_the_run():
    # 0.01 above the top face of the unit box, from x = -1 to x = 3: over the face for x in [0, 1]
    p, q = np.array([[-1.0, 0.5, 1.01]]), np.array([[3.0, 0.5, 1.01]])
    lo, hi = np.zeros((1, 3)), np.ones((1, 3))
    s, point = nearest_on_segments(p, q, lo, hi)
    assert 0.25 <= s[0] <= 0.5
    np.testing.assert_allclose(np.linalg.norm(point - np.clip(point, lo, hi)), 0.01, atol=1e-12)
    s_lo, s_hi = near_stretch(p, q, lo, hi, s, np.array([0.01]), 0.0)
    np.testing.assert_allclose([s_lo[0], s_hi[0]], [0.25, 0.5], atol=1e-9)
