"""Source skeleton transfer (Eq. align): resample an arm skeleton, normalise it by its
base-to-tip span, and lay it along a scenario's gateway-target axis as a relay prior X0.

numpy only (no torch), so the aligned prior also serves as a warm start on its own.

Frames. A normalised skeleton ``p_hat`` has ``p_hat_0 = 0`` and ``p_hat_{N+1} = (1, 0, 0)``:
its x axis is the base-to-tip chord, its z axis is the world vertical made orthogonal to the
chord (so "up" stays up as far as the chord allows) and y = z x x is lateral. Alignment maps
x to the horizontal gateway-target direction, y to the horizontal lateral direction, and z
(the vertical variation) into the altitude corridor.
"""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Integral

import numpy as np

import arm2air_opt as ao
from arm2air_opt import InputError

__all__ = [
    "resample_polyline", "normalise_skeleton", "normalise_many", "stack_skeletons",
    "align_skeleton", "align_many", "query_skeleton", "AlignedPriorStart",
]

# Relative length below which a segment, a chord or a horizontal span counts as zero.
_EPS = 1e-9


# ----------------------------------------------------------------------------- resampling

def resample_polyline(points, n: int) -> np.ndarray:
    """``n`` points evenly spaced by arc length along a polyline, ends included.

    Args:
        points: (K, 3) vertices, metres; consecutive vertices may coincide.
        n: number of output points, >= 2.

    Returns:
        (n, 3) float64; the first and last rows are the polyline's ends exactly.
    """
    pts = _points(points, "points")
    n = _count(n, "n", minimum=2)
    return _resample_many(pts[None], np.array([len(pts)]), n, "points")[0]


def _resample_many(pts: np.ndarray, n_valid: np.ndarray, n: int, field: str) -> np.ndarray:
    """(M, K, 3) padded polylines with (M,) valid counts -> (M, n, 3), vectorised over M.

    Padding rows are replaced by the last valid vertex: zero-length segments leave the arc
    length, and so the resampling, unchanged.
    """
    m, k, _ = pts.shape
    idx = np.minimum(np.arange(k)[None, :], n_valid[:, None] - 1)          # (M, K)
    pts = np.take_along_axis(pts, idx[..., None], axis=1)                   # (M, K, 3)
    seg = np.linalg.norm(np.diff(pts, axis=1), axis=2)                      # (M, K-1)
    cum = np.concatenate([np.zeros((m, 1)), np.cumsum(seg, axis=1)], 1)     # (M, K)
    total = cum[:, -1]                                                      # (M,)
    extent = np.max(np.abs(pts), axis=(1, 2))                               # (M,)
    flat = total <= _EPS * np.maximum(extent, 1.0)
    if np.any(flat):
        bad = int(np.argmax(flat))
        where = field if m == 1 else f"{field}[{bad}]"
        raise InputError(where, pts[bad].tolist(), "is a polyline of zero length (all points coincide)")
    s = np.linspace(0.0, 1.0, n)[None, :] * total[:, None]                  # (M, n) arc positions
    # last vertex at or before each position; zero-length segments are skipped by "<="
    j = np.sum(cum[:, None, :] <= s[:, :, None], axis=2) - 1                # (M, n)
    j = np.clip(j, 0, k - 2)
    c0 = np.take_along_axis(cum, j, axis=1)                                 # (M, n)
    ln = np.take_along_axis(seg, j, axis=1)                                 # (M, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(ln > 0.0, (s - c0) / ln, 0.0)
    frac = np.clip(frac, 0.0, 1.0)[..., None]                               # (M, n, 1)
    p0 = np.take_along_axis(pts, j[..., None], axis=1)                      # (M, n, 3)
    p1 = np.take_along_axis(pts, j[..., None] + 1, axis=1)                  # (M, n, 3)
    out = p0 + frac * (p1 - p0)
    out[:, 0] = pts[:, 0]
    out[:, -1] = pts[:, -1]  # exact ends, whatever the rounding of the cumulative sum
    return out


# -------------------------------------------------------------------------- normalisation

def normalise_skeleton(points, n_nodes: int) -> np.ndarray:
    """The normalised skeleton p_hat of Eq. align, shape (n_nodes, 3), n_nodes = N + 2.

    The (K, 3) skeleton (base -> flange) is resampled to ``n_nodes`` points by arc length,
    translated so p_hat_0 = 0, divided by the base-to-tip span ||p_{N+1} - p_0||, and
    rotated so the tip lies at (1, 0, 0) with the vertical kept as vertical as the chord
    allows (see the module docstring). For a vertical chord the lateral axis is fixed by
    the node farthest from the chord: its offset becomes the +z ("up") direction.

    Invariant under translation, positive scaling and rotation about the vertical.
    """
    pts = _points(points, "points")
    n_nodes = _count(n_nodes, "n_nodes", minimum=2)
    return _normalise(pts[None], np.array([len(pts)]), n_nodes, "points")[0]


def normalise_many(skeletons, n_nodes, n_out: int) -> np.ndarray:
    """:func:`normalise_skeleton` of a padded stack, vectorised.

    Args:
        skeletons: (M, K, 3) metres, rows past ``n_nodes[m]`` ignored.
        n_nodes: (M,) valid vertex counts (2..K), or None for all K.
        n_out: nodes per normalised skeleton (N + 2).

    Returns:
        (M, n_out, 3) float64.
    """
    stack, valid = _stack(skeletons, n_nodes)
    return _normalise(stack, valid, _count(n_out, "n_out", minimum=2), "skeletons")


def _normalise(pts: np.ndarray, n_valid: np.ndarray, n_out: int, field: str) -> np.ndarray:
    p = _resample_many(pts, n_valid, n_out, field)                          # (M, n, 3)
    p = p - p[:, :1]                                                        # (M, n, 3), p_0 = 0
    chord = p[:, -1]                                                        # (M, 3)
    span = np.linalg.norm(chord, axis=1)                                    # (M,)
    size = np.max(np.linalg.norm(p, axis=2), axis=1)                        # (M,)
    closed = span <= _EPS * size
    if np.any(closed):
        bad = int(np.argmax(closed))
        where = field if len(p) == 1 else f"{field}[{bad}]"
        raise InputError(where, pts[bad, : n_valid[bad]].tolist(),
                         "has its tip on its base: the base-to-tip span is zero")
    p = p / span[:, None, None]                                             # (M, n, 3)
    frame = _skeleton_frames(p)                                             # (M, 3, 3) rows e1 e2 e3
    out = np.einsum("mij,mnj->mni", frame, p)                               # (M, n, 3)
    out[:, 0] = 0.0
    out[:, -1] = (1.0, 0.0, 0.0)  # exact, not 1 - 1e-16
    return out


def _skeleton_frames(p: np.ndarray) -> np.ndarray:
    """Rows (e1, e2, e3) per skeleton: e1 along the unit chord, e3 the vertical made
    orthogonal to e1, e2 = e3 x e1 (right-handed, e1 x e2 = e3). p: (M, n, 3), p_0 = 0."""
    e1 = p[:, -1] / np.linalg.norm(p[:, -1], axis=1, keepdims=True)         # (M, 3)
    up = np.array([0.0, 0.0, 1.0])
    e3 = up - e1[:, 2:3] * e1                                               # (M, 3)
    e3_norm = np.linalg.norm(e3, axis=1)                                    # (M,)
    vertical = e3_norm <= 1e-9
    if np.any(vertical):
        # Chord along +-z: "up" is undefined; use the offset of the node farthest from the
        # chord (a yaw-equivariant choice), or world x for a straight vertical skeleton.
        q = p[vertical] * [1.0, 1.0, 0.0]                                  # (V, n, 3) offsets from the chord
        dist = np.linalg.norm(q, axis=2)                                    # (V, n)
        far = q[np.arange(len(q)), np.argmax(dist, axis=1)]                 # (V, 3)
        far_norm = np.linalg.norm(far, axis=1)                              # (V,)
        straight = far_norm <= 1e-9
        safe = np.where(straight, 1.0, far_norm)[:, None]
        e3[vertical] = np.where(straight[:, None], [1.0, 0.0, 0.0], far / safe)
        e3_norm[vertical] = 1.0
    e3 = e3 / e3_norm[:, None]
    e2 = np.cross(e3, e1)                                                   # (M, 3)
    return np.stack([e1, e2, e3], axis=1)                                   # (M, 3, 3)


# ------------------------------------------------------------------------------ alignment

def align_skeleton(p_hat, scenario: ao.Scenario) -> np.ndarray:
    """X0 of Eq. align, shape (N+2, 3): x_i = g + R S p_hat_i + h(p_hat_i) e_z.

    ``R S`` is horizontal: x_hat along the horizontal gateway-target direction u and y_hat
    along the lateral v = e_z x u, both scaled by the horizontal span D = ||(t - g)_xy||.
    ``h`` sets the height: the endpoints' heights interpolated linearly along the chain
    (by node index, i.e. by arc length of the resampled skeleton), clipped into the
    corridor, plus the vertical variation D * z_hat squashed into the headroom above (or
    below) by ``H tanh(D z_hat / H)`` (slope 1 at zero, never past the corridor). Relays are
    then clipped to the workspace box and the corridor; x_0 = g and x_{N+1} = t exactly.
    """
    p = _points(p_hat, "p_hat")
    return align_many(p[None], scenario)[0]


def align_many(p_hats, scenario: ao.Scenario) -> np.ndarray:
    """:func:`align_skeleton` for (M, N+2, 3) normalised skeletons -> (M, N+2, 3) chains."""
    p = np.asarray(p_hats, dtype=np.float64)
    n = scenario.relays
    if p.ndim != 3 or p.shape[1:] != (n + 2, 3):
        raise InputError("p_hats", p.shape, f"must have shape (M, {n + 2}, 3) for N={n}")
    if not np.all(np.isfinite(p)):
        raise InputError("p_hats", p.tolist(), "must be finite")
    g, t = scenario.gateway, scenario.target
    ws = scenario.workspace
    u, v, span_h = _horizontal_axis(scenario)
    xy = g[:2] + span_h * (p[..., 0:1] * u + p[..., 1:2] * v)               # (M, n+2, 2)
    xy = np.clip(xy, ws.min[:2], ws.max[:2])
    z_lo, z_hi = max(ws.z_min, ws.min[2]), min(ws.z_max, ws.max[2])
    s = np.linspace(0.0, 1.0, n + 2)                                        # (n+2,) along the chain
    base = np.clip(g[2] + s * (t[2] - g[2]), z_lo, z_hi)                    # (n+2,)
    lift = span_h * p[..., 2]                                               # (M, n+2) metres
    room = np.where(lift >= 0.0, z_hi - base, base - z_lo)                  # (M, n+2) headroom
    with np.errstate(divide="ignore", invalid="ignore"):
        squashed = np.where(room > 0.0, room * np.tanh(lift / room), 0.0)
    z = np.clip(base + squashed, z_lo, z_hi)                                # (M, n+2)
    out = np.concatenate([xy, z[..., None]], axis=2)                        # (M, n+2, 3)
    out[:, 0] = g
    out[:, -1] = t
    return out


def _horizontal_axis(scenario: ao.Scenario) -> tuple[np.ndarray, np.ndarray, float]:
    """(u, v, D): horizontal unit gateway-target direction, lateral e_z x u, and span (m)."""
    d = scenario.target[:2] - scenario.gateway[:2]
    span = float(np.hypot(*d))
    if span <= _EPS * max(float(np.max(scenario.workspace.size)), 1.0):
        raise InputError("target", scenario.target.tolist(),
                         "lies straight above or below the gateway: the alignment needs a horizontal axis")
    u = d / span
    return u, np.array([-u[1], u[0]]), span


# ---------------------------------------------------------------------------------- query

def query_skeleton(scenario: ao.Scenario, skeletons, n_nodes=None, *, k: int | None = None,
                   rng: np.random.Generator | None = None) -> tuple[int, np.ndarray]:
    """The candidate skeleton that suits the city best, aligned.

    Every candidate is normalised to N+2 nodes and aligned (vectorised), then judged by the
    exact verifier: fewest blocked hops first, ties broken by the shortest longest hop, then
    by the smallest lateral excursion (the largest horizontal distance of a relay from the
    gateway-target line).

    Args:
        scenario: the city.
        skeletons: (M, K, 3) padded stack, or a sequence of (K_m, 3) arrays.
        n_nodes: (M,) valid counts for a padded stack; None when every row is valid.
        k: judge only ``k`` candidates drawn without replacement by ``rng`` (a large library).
        rng: required with ``k``.

    Returns:
        ``(index, chain)``: the index into ``skeletons`` and the (N+2, 3) aligned chain.
    """
    stack, valid = _stack(skeletons, n_nodes)
    pick = _subset(len(stack), k, rng)
    p_hat = _normalise(stack[pick], valid[pick], scenario.relays + 2, "skeletons")
    best, chain = _best_aligned(scenario, p_hat)
    return int(pick[best]), chain


def _best_aligned(scenario: ao.Scenario, p_hat: np.ndarray) -> tuple[int, np.ndarray]:
    chains = align_many(p_hat, scenario)                                    # (M, N+2, 3)
    # The verifier's line-of-sight test alone (evaluate_many's other metrics are not needed
    # here and cost as much again)
    seg, _ = ao.blocked_hops(scenario, chains)
    blocked = np.bincount(np.unique(seg) // (chains.shape[1] - 1), minlength=len(chains))   # (M,)
    d_max = np.linalg.norm(np.diff(chains, axis=1), axis=2).max(axis=1)     # (M,)
    u, v, _ = _horizontal_axis(scenario)
    lateral = np.abs((chains[:, 1:-1, :2] - scenario.gateway[:2]) @ v)      # (M, N)
    order = np.lexsort((lateral.max(axis=1), d_max, blocked))               # last key first
    return int(order[0]), chains[order[0]]


def _subset(m: int, k: int | None, rng: np.random.Generator | None) -> np.ndarray:
    if k is None:
        return np.arange(m)
    k = _count(k, "k", minimum=1)
    if not isinstance(rng, np.random.Generator):
        raise InputError("rng", rng, "must be a numpy.random.Generator when k is given")
    if k >= m:
        return np.arange(m)
    return np.sort(rng.choice(m, size=k, replace=False))


class AlignedPriorStart:
    """Warm start for :func:`arm2air_opt.solve`: ``propose(scenario)`` gives the (N, 3)
    relays of the best aligned skeleton of a library (see :func:`query_skeleton`).

    The library's normalised skeletons are cached per relay count N, so repeated proposals
    cost one alignment and one batched verification.
    """

    name = "aligned-prior"

    def __init__(self, skeletons, n_nodes=None, *, k: int | None = None,
                 rng: np.random.Generator | None = None):
        stack, valid = _stack(skeletons, n_nodes)
        stack.setflags(write=False)
        self.skeletons = stack
        self.n_nodes = valid
        self.k = None if k is None else _count(k, "k", minimum=1)
        if self.k is not None and not isinstance(rng, np.random.Generator):
            raise InputError("rng", rng, "must be a numpy.random.Generator when k is given")
        self._rng = rng
        self._normalised: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.skeletons)

    def normalised(self, relays: int) -> np.ndarray:
        """(M, relays+2, 3) normalised library (cached)."""
        if relays not in self._normalised:
            self._normalised[relays] = _normalise(self.skeletons, self.n_nodes, relays + 2, "skeletons")
        return self._normalised[relays]

    def query(self, scenario: ao.Scenario) -> tuple[int, np.ndarray]:
        """``(index, chain)`` as :func:`query_skeleton` returns them."""
        pick = _subset(len(self.skeletons), self.k, self._rng)
        best, chain = _best_aligned(scenario, self.normalised(scenario.relays)[pick])
        return int(pick[best]), chain

    def propose(self, scenario: ao.Scenario) -> np.ndarray:
        """(N, 3) relay positions, metres."""
        return self.query(scenario)[1][1:-1].copy()


# ----------------------------------------------------------------------------- validation

def stack_skeletons(skeletons: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """Pad (K_m, 3) skeletons into an (M, K_max, 3) stack (padding repeats the last point)
    and return it with the (M,) valid counts."""
    items = [_points(s, f"skeletons[{i}]") for i, s in enumerate(skeletons)]
    if not items:
        raise InputError("skeletons", [], "needs at least one skeleton")
    k = max(len(s) for s in items)
    stack = np.stack([np.vstack([s, np.repeat(s[-1:], k - len(s), axis=0)]) for s in items])
    return stack, np.array([len(s) for s in items], dtype=np.int64)


def _stack(skeletons, n_nodes) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(skeletons, np.ndarray) and skeletons.ndim == 3:
        arr = np.array(skeletons, dtype=np.float64)
    elif isinstance(skeletons, (list, tuple)) and n_nodes is None:
        return stack_skeletons(skeletons)
    else:
        arr = _as_float(skeletons, "skeletons")
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.shape[0] == 0 or arr.shape[1] < 2:
        raise InputError("skeletons", arr.shape, "must have shape (M, K, 3) with M >= 1, K >= 2")
    if not np.all(np.isfinite(arr)):
        raise InputError("skeletons", arr.tolist(), "must be finite")
    m, k, _ = arr.shape
    if n_nodes is None:
        return arr, np.full(m, k, dtype=np.int64)
    counts = np.asarray(n_nodes)
    if counts.shape != (m,) or counts.dtype.kind not in "iu":
        raise InputError("n_nodes", n_nodes, f"must be {m} integers (one per skeleton)")
    if np.any(counts < 2) or np.any(counts > k):
        raise InputError("n_nodes", counts.tolist(), f"must lie in [2, {k}]")
    return arr, counts.astype(np.int64)


def _points(points, field: str) -> np.ndarray:
    arr = _as_float(points, field)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) < 2:
        raise InputError(field, arr.shape, "must have shape (K, 3) with K >= 2")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, arr.tolist(), "must be finite")
    return arr


def _as_float(value, field: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be an array of numbers") from None
    return arr


def _count(value, field: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or int(value) < minimum:
        raise InputError(field, value, f"must be an integer >= {minimum}")
    return int(value)
