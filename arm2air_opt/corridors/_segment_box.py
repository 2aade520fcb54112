"""Distance from segments to axis-aligned boxes, in closed form, batched.

Along a segment x(t) = p + t d, t in [0, 1], the squared distance to a box [lo, hi] is
f(t) = sum_k (x_k(t) - clip(x_k(t), lo_k, hi_k))^2: convex and piecewise quadratic, with a new
piece wherever a coordinate crosses lo_k or hi_k (at most six breakpoints, seven pieces). On a
piece each coordinate is below, inside or above its box interval throughout, so the piece's
quadratic and its minimiser (or where it meets a level) follow from the coefficients. Every
function here takes T segments and T boxes at once ((T, 3) arrays) and works piece by piece
over the (T, 7) table, with no iteration to converge.
"""

from __future__ import annotations

import numpy as np

__all__ = ["nearest_on_segments", "near_stretch"]

_PIECES = 7


def _pieces(p: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """The pieces' ends ``a``, ``b`` (T, 7) and the coefficients ``A``, ``B``, ``C`` (T, 7) of
    f(t) = A t^2 + B t + C on each."""
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.concatenate([(lo - p) / d, (hi - p) / d], axis=1)           # (T, 6)
    cross = np.where(np.isfinite(cross), np.clip(cross, 0.0, 1.0), 0.0)
    ends = np.sort(np.concatenate([np.zeros((len(p), 1)), cross, np.ones((len(p), 1))], axis=1), axis=1)
    a, b = ends[:, :-1], ends[:, 1:]                                           # (T, 7)
    mid = p[:, None, :] + ((a + b) / 2.0)[:, :, None] * d[:, None, :]          # (T, 7, 3)
    below, above = mid < lo[:, None, :], mid > hi[:, None, :]
    # on the piece, the coordinate's excess over its box is p_k - bound_k + t d_k, or 0 inside
    bound = np.where(below, lo[:, None, :], hi[:, None, :])
    out = below | above
    e0 = np.where(out, p[:, None, :] - bound, 0.0)
    e1 = np.where(out, np.broadcast_to(d[:, None, :], out.shape), 0.0)
    A = np.sum(e1 * e1, axis=2)
    B = 2.0 * np.sum(e0 * e1, axis=2)
    C = np.sum(e0 * e0, axis=2)
    return a, b, A, B, C


def nearest_on_segments(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """For segments p -> q and boxes [lo, hi] (all (T, 3)): the parameter s (T,) of each
    segment's point nearest its box and that point (T, 3). Where a stretch of the segment is
    nearest throughout (a run along a face, or through the box), s is the middle of the first
    such piece."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    d = q - p
    a, b, A, B, C = _pieces(p, d, lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(A > 0.0, np.clip(-B / (2.0 * A), a, b), (a + b) / 2.0)
    f = (A * t + B) * t + C
    rows = np.arange(len(p))
    # the first piece within a rounding of the least distance: ties go to the segment's start
    best = np.argmax(f <= f.min(axis=1, keepdims=True) * (1 + 1e-12) + 1e-18, axis=1)
    s = t[rows, best]
    return s, p + s[:, None] * d


def near_stretch(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray, s: np.ndarray,
                 dist: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The ends (s_lo, s_hi) (T,) of the stretch of each segment p -> q within ``tol`` of
    ``dist`` (T,), its least distance to its box [lo, hi], reached at s (T,): the level set
    f(t) <= (dist + tol)^2, an interval around s since f is convex. A hop that runs along a
    face has a long stretch."""
    p, q = np.asarray(p, float), np.asarray(q, float)
    a, b, A, B, C = _pieces(p, q - p, lo, hi)
    level = ((np.asarray(dist, float) + tol) ** 2)[:, None]
    # each piece's interval where A t^2 + B t + (C - level) <= 0, cut to the piece
    # (A = 0 means every coordinate outside the box stays put on the piece, so B = 0: f is constant)
    c = C - level
    disc = B * B - 4.0 * A * c
    quad = A > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        r1 = np.where(quad, (-B - root) / (2.0 * A), -np.inf)
        r2 = np.where(quad, (-B + root) / (2.0 * A), np.inf)
    some = np.where(quad, disc >= 0.0, c <= 0.0)
    first, last = np.maximum(a, r1), np.minimum(b, r2)
    held = some & (first <= last)
    s = np.asarray(s, float)
    s_lo = np.minimum(np.where(held, first, np.inf).min(axis=1), s)
    s_hi = np.maximum(np.where(held, last, -np.inf).max(axis=1), s)
    return np.clip(s_lo, 0.0, 1.0), np.clip(s_hi, 0.0, 1.0)
