"""Region maths shared by the corridor builders: the domain a chain can reach, the parts
near it, containment, segment-region touching, coverage, Chebyshev centres, padding,
polytope adjacency and vertices. Regions are ``{x : a x <= b}`` with unit rows."""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import HalfspaceIntersection, QhullError

from .._errors import DeadlineExceeded
from ..scene._scenario import Scenario
from ._small_lp import OPTIMAL, small_lp

__all__: list[str] = []

_CONTAIN_TOL = 1e-9         # m: a point this far outside a face still counts as inside
_ADJ_TOL = 1e-7             # m: slack of the iris adjacency LP (touching faces count)
_CHUNK = 1_000_000          # (point, region, face) triples per vectorised chunk (~8 MB)
_MAX_BINS = 64              # plan bins per axis of the point-in-boxes test
_REACH_PAD_M = 1e-3         # m: the reach box is padded so rounding never cuts a reachable point


def _domain(scn: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The free-space box, each (3,): workspace x, y and the altitude corridor z, cut to the
    bounding box of the space a chain can reach. Node k of a chain is within k r_max of the
    gateway and (N+1-k) r_max of the target, so every node lies in the spheroid
    |x - g| + |x - t| <= (N+1) r_max; nothing outside its box can hold a hop."""
    ws = scn.workspace
    lo = np.array([ws.min[0], ws.min[1], ws.z_min])
    hi = np.array([ws.max[0], ws.max[1], ws.z_max])
    g, t = scn.gateway, scn.target
    major = 0.5 * scn.n_hops * scn.r_max
    span = float(np.linalg.norm(t - g))
    if span > 2.0 * major:
        return lo, hi                      # no chain reaches; solve() says so before corridors
    u = (t - g) / span if span > 0 else np.zeros(3)
    minor = np.sqrt(max(major**2 - (0.5 * span) ** 2, 0.0))
    half = np.sqrt(major**2 * u**2 + minor**2 * (1.0 - u**2)) + _REACH_PAD_M
    centre = 0.5 * (g + t)
    return np.maximum(lo, np.minimum(centre - half, hi)), np.minimum(hi, np.maximum(centre + half, lo))


def _check_deadline(deadline: float | None, what: str) -> None:
    if deadline is not None and time.perf_counter() > deadline:
        raise DeadlineExceeded(what)


def _near_parts(scn: Scenario, margin: float, d_lo, d_hi) -> np.ndarray:
    """Indices (into ``scn.obstacles``) of the parts whose inflated box meets the domain."""
    obs = scn.obstacles
    return np.flatnonzero(np.all((obs.aabb_min - margin < d_hi) & (obs.aabb_max + margin > d_lo), axis=1))


def _contains(a, b, lo, hi, pts, tol) -> np.ndarray:
    r = len(b)
    out = np.zeros((len(pts), r), dtype=bool)
    if r == 0 or len(pts) == 0:
        return out
    step = max(1, _CHUNK // (r * a.shape[1]))
    for s in range(0, len(pts), step):
        p = pts[s : s + step]
        if lo is not None:  # boxes: three interval tests instead of six dot products
            out[s : s + step] = np.all((p[:, None] >= lo - tol) & (p[:, None] <= hi + tol), axis=2)
        else:
            lhs = (p @ a.reshape(-1, 3).T).reshape(len(p), r, -1)
            out[s : s + step] = np.all(lhs <= b + tol, axis=2)
    return out


def _touching(a, b, p, q) -> np.ndarray:
    """Cyrus-Beck: segment p + s (q - p), s in [0, 1], against every region at once."""
    r, f = a.shape[:2]
    out = np.zeros((len(p), r), dtype=bool)
    if r == 0 or len(p) == 0:
        return out
    flat = a.reshape(-1, 3).T
    step = max(1, _CHUNK // (r * f))
    for s in range(0, len(p), step):
        ps, ds = p[s : s + step], q[s : s + step] - p[s : s + step]
        num = b - (ps @ flat).reshape(len(ps), r, f)  # a.(p + s d) <= b  <=>  s den <= num
        den = (ds @ flat).reshape(len(ps), r, f)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = num / den
        s_lo = np.max(np.where(den < 0, ratio, 0.0), axis=2, initial=0.0)
        s_hi = np.min(np.where(den > 0, ratio, 1.0), axis=2, initial=1.0)
        parallel_outside = np.any((den == 0) & (num < 0), axis=2)
        out[s : s + step] = (s_lo < s_hi) & ~parallel_outside
    return out


def _covered_fraction(a, b, lo, hi, sample) -> float:
    """Fraction of ``sample`` in the union; polytopes are tried in turn on the points still
    uncovered, so the cost falls as coverage grows; boxes are binned (``_in_any_box``)."""
    if sample is None:
        return float("nan")
    if len(sample) == 0:
        return 1.0  # no free volume: vacuously covered
    if lo is not None:
        return float(np.mean(_in_any_box(sample, lo - _CONTAIN_TOL, hi + _CONTAIN_TOL, strict=False)))
    left = sample
    for r in range(len(b)):
        inside = np.all(left @ a[r].T <= b[r] + _CONTAIN_TOL, axis=1)
        left = left[~inside]
        if len(left) == 0:
            break
    return 1.0 - len(left) / len(sample)


def _in_any_box(pts, lo, hi, strict: bool) -> np.ndarray:
    """(P,) bool: point p lies in at least one box [lo[k], hi[k]] (each (K, 3)); strictly
    inside when ``strict``, else on or inside. The points are binned on a plan grid and each
    bin tested against the boxes that meet it, so the work is about P times the boxes per bin,
    not P K."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    out = np.zeros(len(pts), dtype=bool)
    if len(lo) == 0 or len(pts) == 0:
        return out
    n = int(np.clip(np.sqrt(len(lo) / 4.0), 1, _MAX_BINS))      # about four boxes per bin and axis
    p_min, p_max = pts.min(axis=0), pts.max(axis=0)
    edges = [np.linspace(p_min[k], p_max[k], n + 1) for k in range(2)]
    # bin of each point (a point on an inner edge goes to the upper bin; the last edge is closed)
    ij = [np.clip(np.searchsorted(edges[k], pts[:, k], side="right") - 1, 0, n - 1) for k in range(2)]
    flat = ij[0] * n + ij[1]
    order = np.argsort(flat, kind="stable")
    starts = np.searchsorted(flat[order], np.arange(n * n + 1))
    # the bins a box meets (closed, so that a point on a box face is tested against it)
    first = [np.clip(np.searchsorted(edges[k], lo[:, k], side="right") - 1, 0, n - 1) for k in range(2)]
    last = [np.clip(np.searchsorted(edges[k], hi[:, k], side="right") - 1, 0, n - 1) for k in range(2)]
    for i in range(n):
        in_i = (first[0] <= i) & (last[0] >= i)
        for j in range(n):
            sel = order[starts[i * n + j] : starts[i * n + j + 1]]
            if len(sel) == 0:
                continue
            near = np.flatnonzero(in_i & (first[1] <= j) & (last[1] >= j))
            if len(near) == 0:
                continue
            bl, bh = lo[near], hi[near]
            step = max(1, _CHUNK // (3 * len(near)))
            for s in range(0, len(sel), step):
                p = pts[sel[s : s + step], None]
                hit = (p > bl) & (p < bh) if strict else (p >= bl) & (p <= bh)
                out[sel[s : s + step]] = np.any(np.all(hit, axis=2), axis=1)
    return out


def _chebyshev(a, b) -> tuple[np.ndarray | None, float]:
    """Largest inscribed ball of {a x <= b}: max rho s.t. a x + |a_i| rho <= b, rho >= 0."""
    norms = np.linalg.norm(a, axis=1)
    status, x = small_lp([0.0, 0.0, 0.0, -1.0], np.column_stack([a, norms]), b, [-np.inf] * 3 + [0.0], [np.inf] * 4)
    if status != OPTIMAL:
        return None, -math.inf
    return x[:3].copy(), float(x[3])


def _pad(regions) -> tuple[np.ndarray, np.ndarray]:
    f = max((len(rb) for _, rb in regions), default=1)
    a = np.zeros((len(regions), f, 3))
    b = np.ones((len(regions), f))
    for r, (ra, rb) in enumerate(regions):
        a[r, : len(rb)], b[r, : len(rb)] = ra, rb
    return a, b


def _polytope_adjacency(regions) -> np.ndarray:
    """Regions share a point: a cheap vertex test first, an LP on the rest."""
    n = len(regions)
    adj = np.eye(n, dtype=bool)
    verts = [_vertices(ra, rb) for ra, rb in regions]
    big = 1e300
    box_lo = np.array([vx.min(axis=0) if vx is not None else np.full(3, -big) for vx in verts]).reshape(n, 3)
    box_hi = np.array([vx.max(axis=0) if vx is not None else np.full(3, big) for vx in verts]).reshape(n, 3)
    near = np.all((box_lo[:, None] <= box_hi[None] + _ADJ_TOL) & (box_lo[None] <= box_hi[:, None] + _ADJ_TOL),
                  axis=2)
    for r, s in zip(*np.nonzero(np.triu(near, 1))):
        (ar, br), (as_, bs) = regions[r], regions[s]
        hit = (verts[s] is not None and np.any(np.all(verts[s] @ ar.T <= br + _ADJ_TOL, axis=1))) or (
            verts[r] is not None and np.any(np.all(verts[r] @ as_.T <= bs + _ADJ_TOL, axis=1)))
        if not hit:
            status, _ = small_lp(np.zeros(3), np.vstack([ar, as_]), np.concatenate([br, bs]) + _ADJ_TOL,
                                 [-np.inf] * 3, [np.inf] * 3)
            hit = status == OPTIMAL
        adj[r, s] = adj[s, r] = hit
    return adj


def _vertices(a, b) -> np.ndarray | None:
    """(V, 3) vertices of a bounded {a x <= b} with an interior; None when degenerate."""
    centre, radius = _chebyshev(a, b)
    if centre is None or radius <= 1e-9:
        return None
    try:
        return HalfspaceIntersection(np.column_stack([a, -b]), centre).intersections
    except (QhullError, ValueError):
        return None
