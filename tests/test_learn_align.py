"""Skeleton alignment (Eq. align): resampling, normalisation, alignment and the query."""

import pathlib

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_learn._align import (
    AlignedPriorStart, align_many, align_skeleton, normalise_many, normalise_skeleton, query_skeleton,
    resample_polyline, stack_skeletons,
)
from conftest import imported_packages, wall_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _arm(rng, k=9) -> np.ndarray:
    """A random (k, 3) arm-like polyline that moves forward on the whole."""
    steps = rng.normal(size=(k - 1, 3)) * 0.3 + [0.4, 0.0, 0.05]
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)]) + rng.normal(size=3)


def _open_scenario(relays=7) -> ao.Scenario:
    return wall_scenario(relays, buildings=())


# ----------------------------------------------------------------------------- resampling

def test_resample_of_a_straight_line_is_evenly_spaced_with_exact_ends():
    # uneven vertices and a coincident pair on the segment (1, 2, 3) -> (11, -3, 8)
    a, b = np.array([1.0, 2.0, 3.0]), np.array([11.0, -3.0, 8.0])
    s = np.array([0.0, 0.05, 0.05, 0.4, 0.41, 0.9, 1.0])
    line = a + s[:, None] * (b - a)
    out = resample_polyline(line, 6)
    np.testing.assert_allclose(out, a + np.linspace(0, 1, 6)[:, None] * (b - a), atol=1e-12)
    assert np.array_equal(out[0], a) and np.array_equal(out[-1], b)
    gaps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    np.testing.assert_allclose(gaps, np.linalg.norm(b - a) / 5, rtol=1e-12)


def test_resample_matches_an_independent_arc_length_interpolation():
    rng = np.random.default_rng(1)
    pts = np.cumsum(rng.normal(size=(10, 3)), axis=0)
    pts = np.insert(pts, 4, pts[4], axis=0)  # a coincident vertex
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(cum) > 0])
    s = np.linspace(0.0, cum[-1], 13)
    expect = np.stack([np.interp(s, cum[keep], pts[keep, i]) for i in range(3)], axis=1)
    np.testing.assert_allclose(resample_polyline(pts, 13), expect, atol=1e-12)


def test_zero_length_polyline_and_bad_input_raise_input_errors():
    with pytest.raises(ao.InputError, match="zero length") as err:
        resample_polyline(np.ones((4, 3)), 5)
    assert err.value.field == "points"
    with pytest.raises(ao.InputError) as err:
        resample_polyline(np.zeros((4, 2)), 5)
    assert err.value.field == "points"
    with pytest.raises(ao.InputError) as err:
        resample_polyline(np.eye(3), 1)
    assert err.value.field == "n"
    with pytest.raises(ao.InputError, match="tip on its base"):
        normalise_skeleton([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0]], 5)


# -------------------------------------------------------------------------- normalisation

def test_normalised_skeleton_starts_at_zero_and_ends_on_plus_x():
    rng = np.random.default_rng(2)
    for _ in range(5):
        p = normalise_skeleton(_arm(rng), 9)
        assert p.shape == (9, 3)
        assert np.array_equal(p[0], [0.0, 0.0, 0.0]) and np.array_equal(p[-1], [1.0, 0.0, 0.0])


def test_normalisation_is_an_isometry_up_to_the_span():
    rng = np.random.default_rng(3)
    arm = _arm(rng)
    res = resample_polyline(arm, 9)
    span = np.linalg.norm(res[-1] - res[0])
    p = normalise_skeleton(arm, 9)
    pair = lambda x: np.linalg.norm(x[:, None] - x[None], axis=2)  # noqa: E731
    np.testing.assert_allclose(pair(p), pair(res) / span, atol=1e-12)


@pytest.mark.parametrize("vertical", [False, True])
def test_normalisation_is_invariant_to_yaw_scale_and_translation(vertical):
    rng = np.random.default_rng(4)
    arm = _arm(rng)
    if vertical:  # base -> tip straight up, the elbow off to one side
        arm = np.array([[0, 0, 0], [0.1, 0, 0.3], [0.4, 0.2, 0.6], [0.2, 0.1, 0.9], [0, 0, 1.2]], float)
    ref = normalise_skeleton(arm, 8)
    assert np.all(np.isfinite(ref)) and np.array_equal(ref[-1], [1.0, 0.0, 0.0])
    for _ in range(4):
        moved = (arm @ _yaw(rng.uniform(-np.pi, np.pi)).T) * rng.uniform(0.01, 100) + rng.normal(size=3) * 50
        np.testing.assert_allclose(normalise_skeleton(moved, 8), ref, atol=1e-9)


def test_the_vertical_stays_vertical_for_a_skeleton_in_a_vertical_plane():
    # an elbow-up arm in the plane y = 2 reaching along +y: the bend must become +z, no lateral
    t = np.linspace(0, 1, 9)
    arm = np.stack([np.full(9, 2.0), 3.0 * t, 0.5 + 1.2 * np.sin(np.pi * t) + 0.4 * t], axis=1)
    p = normalise_skeleton(arm, 9)
    np.testing.assert_allclose(p[:, 1], 0.0, atol=1e-12)
    assert np.all(p[1:-1, 2] > 0)


def test_padded_stacks_normalise_like_single_skeletons():
    rng = np.random.default_rng(5)
    arms = [_arm(rng, k) for k in (8, 10, 9)]
    stack, counts = stack_skeletons(arms)
    stack[0, 8:] = 1e3  # padding rows are ignored whatever they hold
    out = normalise_many(stack, counts, 9)
    for i, arm in enumerate(arms):
        np.testing.assert_allclose(out[i], normalise_skeleton(arm, 9), atol=1e-12)
    with pytest.raises(ao.InputError) as err:
        normalise_many(stack, np.array([8, 11, 9]), 9)
    assert err.value.field == "n_nodes"


# ------------------------------------------------------------------------------ alignment

def test_a_straight_skeleton_aligns_to_the_straight_chain():
    scn = wall_scenario()
    p_hat = normalise_skeleton([[0, 0, 0], [0.3, 0, 0], [2.0, 0, 0]], scn.relays + 2)
    x0 = align_skeleton(p_hat, scn)
    # g = (5, 45, 3), t = (85, 45, 5), corridor [3, 10]: heights interpolate linearly
    np.testing.assert_allclose(x0, ao.straight_chain(scn), atol=1e-12)


def test_alignment_closed_form_for_a_lifted_and_shifted_node():
    scn = wall_scenario(relays=1)  # three nodes: g, one relay, t
    p_hat = np.array([[0.0, 0.0, 0.0], [0.5, 0.1, 0.02], [1.0, 0.0, 0.0]])
    x = align_skeleton(p_hat, scn)
    d = 80.0  # horizontal span: g = (5, 45, 3), t = (85, 45, 5)
    base = 4.0  # halfway between the endpoint heights
    room = 10.0 - base
    assert x[1, 0] == pytest.approx(5 + 0.5 * d) and x[1, 1] == pytest.approx(45 + 0.1 * d)
    assert x[1, 2] == pytest.approx(base + room * np.tanh(0.02 * d / room), rel=1e-12)
    below = align_skeleton(p_hat * [1, 1, -1], scn)
    assert below[1, 2] == pytest.approx(base - 1.0 * np.tanh(0.02 * d / 1.0), rel=1e-12)


def test_aligned_chains_end_exactly_on_g_and_t_and_keep_relays_in_corridor_and_workspace():
    rng = np.random.default_rng(6)
    cities = [ao.generate_city("grid", 3), ao.generate_city("downtown", 7, relays=9), wall_scenario()]
    for scn in cities:
        ws = scn.workspace
        arms = np.stack([_arm(rng) * [1, 4, 4] for _ in range(40)])  # wide and tall: forces clipping
        x0 = align_many(normalise_many(arms, None, scn.relays + 2), scn)
        assert x0.shape == (40, scn.relays + 2, 3)
        assert np.all(x0[:, 0] == scn.gateway) and np.all(x0[:, -1] == scn.target)
        relays = x0[:, 1:-1]
        assert np.all(relays >= ws.min) and np.all(relays <= ws.max)
        assert np.all(relays[..., 2] >= ws.z_min) and np.all(relays[..., 2] <= ws.z_max)
        m = ao.evaluate_many(scn, x0)
        assert m.relay_altitude_ok.all() and m.relay_in_workspace.all() and m.endpoints_ok.all()


def test_align_many_equals_looped_align_skeleton():
    rng = np.random.default_rng(7)
    scn = ao.generate_city("uniform", 2)
    p = normalise_many(np.stack([_arm(rng) for _ in range(6)]), None, scn.relays + 2)
    batched = align_many(p, scn)
    for i in range(6):
        np.testing.assert_array_equal(batched[i], align_skeleton(p[i], scn))
    with pytest.raises(ao.InputError) as err:
        align_skeleton(p[0, :5], scn)
    assert err.value.field == "p_hats"


# ---------------------------------------------------------------------------------- query

def _hand_made_library(scn):
    """Arc-shaped arms bending sideways and up (all blocked in grid-3), plus one arm that
    follows a verified corridor of the city, seen in another frame (yawed, 1 % scale)."""
    t = np.linspace(0, 1, 9)
    arms = [np.stack([t, a * np.sin(np.pi * t), b * np.sin(np.pi * t)], axis=1)
            for a in (-0.5, -0.15, 0.0, 0.3, 0.5) for b in (0.0, 0.3)]
    route = ao.coarse_chain(scn).chain
    good = (route - route[0]) @ _yaw(0.7).T * 0.01 + [0.1, 0.2, 0.3]
    arms.insert(6, good)
    return np.stack(arms), 6


def test_query_picks_a_non_blocked_candidate_when_one_exists():
    scn = ao.generate_city("grid", 3)
    arms, good = _hand_made_library(scn)
    index, chain = query_skeleton(scn, arms)
    m = ao.evaluate(scn, chain)
    assert index == good and m.hop_los.all()
    assert np.array_equal(chain[0], scn.gateway) and np.array_equal(chain[-1], scn.target)
    # oracle: one candidate at a time, ranked by (blocked hops, longest hop)
    keys = []
    for arm in arms:
        mi = ao.evaluate(scn, align_skeleton(normalise_skeleton(arm, scn.relays + 2), scn))
        keys.append((int((~mi.hop_los).sum()), mi.d_max_m))
    assert index == min(range(len(arms)), key=lambda i: keys[i])
    assert sum(k[0] == 0 for k in keys) == 1  # the others are all blocked


def test_query_breaks_ties_by_the_longest_hop_then_by_the_first_index():
    scn = _open_scenario()  # nothing blocks: the shortest longest hop wins
    t = np.linspace(0, 1, 9)
    wavy = np.stack([t, 0.2 * np.sin(2 * np.pi * t), 0 * t], axis=1)
    straight = np.stack([t, 0 * t, 0 * t], axis=1)
    index, chain = query_skeleton(scn, np.stack([wavy, straight, straight]))
    assert index == 1
    np.testing.assert_allclose(chain, ao.straight_chain(scn), atol=1e-12)


def test_query_accepts_ragged_lists_and_random_subsets():
    scn = ao.generate_city("grid", 3)
    arms, good = _hand_made_library(scn)
    ragged = [arm[: 8 + i % 2] if i != good else arm for i, arm in enumerate(arms)]
    assert query_skeleton(scn, ragged)[0] == good
    a = query_skeleton(scn, arms, k=4, rng=np.random.default_rng(0))
    b = query_skeleton(scn, arms, k=4, rng=np.random.default_rng(0))
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    with pytest.raises(ao.InputError) as err:
        query_skeleton(scn, arms, k=4)
    assert err.value.field == "rng"


def test_aligned_prior_start_proposes_the_queried_relays():
    scn = ao.generate_city("grid", 3)
    arms, good = _hand_made_library(scn)
    start = AlignedPriorStart(arms)
    relays = start.propose(scn)
    assert relays.shape == (scn.relays, 3)
    np.testing.assert_array_equal(relays, query_skeleton(scn, arms)[1][1:-1])
    assert ao.evaluate(scn, relays).hop_los.all()
    assert start.propose(scn) is not relays and len(start) == len(arms)  # cached, still fresh arrays
    other = start.propose(_open_scenario(relays=4))
    assert other.shape == (4, 3)


def test_alignment_module_is_numpy_only():
    names = imported_packages(ROOT / "arm2air_learn" / "_align.py")
    assert names <= {"__future__", "collections", "numbers", "numpy", "arm2air_opt"}, names
