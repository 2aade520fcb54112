"""General polytope cities: Drake Iris regions grown from greedy seeds until a measured
coverage target is met, each repaired so that no inflated part pokes into it, plus a free
box around an endpoint that no region holds."""

from __future__ import annotations

import itertools

import numpy as np
from scipy.spatial import HalfspaceIntersection

from .._errors import InputError
from ..scene._geometry import Box
from ..scene._scenario import Scenario
from ._regions import _ADJ_TOL, _CONTAIN_TOL, _REACH_PAD_M, _check_deadline, _domain, _near_parts
from ._small_lp import INFEASIBLE, OPTIMAL, small_lp

__all__: list[str] = []

_IRIS_MAX_REGIONS = 60
_IRIS_CANDIDATES = 4_000    # seed candidates drawn per batch
_IRIS_BATCHES = 4           # fresh candidate batches before giving up on the target
_IRIS_ATTEMPTS_PER_REGION = 3
_IRIS_ITERATIONS = 2
_IRIS_TERMINATION = 0.05    # relative ellipsoid volume gain that ends a region's rounds
_IRIS_REPAIR_M = 1e-3       # m: a face this close to separating a part is pulled in without an LP
_POLYTOPE_PREFILTER = 20.0  # x margin: how far past its box an inflated polytope may reach
# Iris's cost grows with its obstacles: it is first given the parts within this distance of its
# seed, then again with every other part its region meets, until it meets none (see ``grow`` in
# ``_iris_regions``).
_IRIS_NEAR_M = 20.0


def _inflated_polytopes(scn: Scenario, margin: float, d_lo, d_hi):
    """``(A, b + margin, vertices)`` of every inflated part whose bounding box meets the domain."""
    out = []
    parts = [part for bld in scn.buildings for part in bld.parts]
    # Shifted faces can move a sharp vertex further than margin: a generous box prefilter,
    # then the exact test on the inflated vertices.
    for k in _near_parts(scn, _POLYTOPE_PREFILTER * margin + _REACH_PAD_M, d_lo, d_hi):
        part = parts[k]
        a, b = part.halfspaces
        b = b + margin
        if isinstance(part, Box):
            vx = Box(part.min - margin, part.max + margin).vertices
        else:
            vx = HalfspaceIntersection(np.column_stack([a, -b]), part.vertices.mean(axis=0)).intersections
        if np.all(vx.max(axis=0) > d_lo) and np.all(vx.min(axis=0) < d_hi):
            out.append((a, b, vx))
    return out


def _endpoint_boxes(scn: Scenario, margin: float, regions) -> list[tuple[np.ndarray, np.ndarray]]:
    """A free box around the gateway and around the target when no region holds them.

    The first and last hops need a region that holds their fixed end. Iris can miss one, for
    instance at the corridor floor beside low buildings whose inflated tops reach just into
    the corridor. The box starts as the cube inside the endpoint's clearance ball and grows
    face by face (bisection) until it would meet an inflated part or leave the domain.
    """
    d_lo, d_hi = _domain(scn)
    parts = _inflated_polytopes(scn, margin, d_lo, d_hi)
    out = []
    for point in (scn.gateway, scn.target):
        if not np.all((point >= d_lo) & (point <= d_hi)):
            continue
        if any(np.all(a @ point <= b + _CONTAIN_TOL) for a, b in regions + out):
            continue
        clearance = min((float(np.max(a @ point - b)) for a, b, _ in parts), default=np.inf)
        if clearance <= 0.0:
            continue                       # the endpoint lies within margin_m of a building
        half = min(clearance / np.sqrt(3.0), float(np.max(d_hi - d_lo)))
        lo, hi = np.maximum(point - half, d_lo), np.minimum(point + half, d_hi)
        for _ in range(2):                 # two rounds: a face may move once its neighbours did
            for axis, side in itertools.product(range(3), (0, 1)):
                lo, hi = _grow_face(lo, hi, axis, side, d_lo, d_hi, parts)
        eye = np.eye(3)
        out.append((np.vstack([eye, -eye]), np.concatenate([hi, -lo])))
    return out


def _grow_face(lo, hi, axis, side, d_lo, d_hi, parts, steps: int = 20):
    """Move one face of a free box outward as far as it stays free (bisection)."""
    limit = d_hi[axis] if side else d_lo[axis]
    current = hi[axis] if side else lo[axis]

    def moved(value):
        l2, h2 = lo.copy(), hi.copy()
        (h2 if side else l2)[axis] = value
        return l2, h2

    if _box_is_free(*moved(limit), parts):
        return moved(limit)
    good, bad = current, limit
    for _ in range(steps):
        mid = 0.5 * (good + bad)
        if _box_is_free(*moved(mid), parts):
            good = mid
        else:
            bad = mid
    return moved(good)


def _box_is_free(lo, hi, parts) -> bool:
    """No inflated part meets the box's interior (LP: deepest point of the part in the box)."""
    for a, b, vx in parts:
        if np.any(vx.max(axis=0) <= lo) or np.any(vx.min(axis=0) >= hi):
            continue
        status, x = small_lp([0.0, 0.0, 0.0, -1.0], np.column_stack([a, np.ones(len(b))]), b,
                             [*lo, -np.inf], [*hi, 1.0])
        if status == OPTIMAL and x[3] > _ADJ_TOL:
            return False
    return True


def _separate(a, b, parts, verts, first) -> tuple[np.ndarray, np.ndarray]:
    """Make one face of region {a x <= b} exactly separate every inflated part.

    IRIS's planes are tangent to the parts up to its solver's tolerance (tens of
    micrometres seen), which is more than ``LOS_TOL_M``. For each part, the region's face
    that comes closest to having every part vertex on its outer side is pulled in until it
    does; a part the faces only exclude together is checked by an LP and, if it really
    meets the region, cut off the same way. ``verts`` stacks the parts' vertices, part k's
    starting at row ``first[k]``.
    """
    gap = np.minimum.reduceat(verts @ a.T, first, axis=0) - b  # (parts, faces): >= 0 separates
    best = np.argmax(gap, axis=1)
    short = gap[np.arange(len(parts)), best]
    b = b.copy()
    for k in np.flatnonzero(short < 0.0):
        if short[k] < -_IRIS_REPAIR_M:
            pa, pb, _ = parts[k]
            # deepest t with a point of the region t inside every face of the part
            stacked = np.vstack([np.column_stack([a, np.zeros(len(b))]), np.column_stack([pa, np.ones(len(pb))])])
            status, x = small_lp([0.0, 0.0, 0.0, -1.0], stacked, np.concatenate([b, pb]),
                                 [-np.inf] * 4, [np.inf] * 3 + [1.0])
            if status == INFEASIBLE or (status == OPTIMAL and x[3] < -_ADJ_TOL):
                continue  # disjoint, with room to spare
        j = best[k]
        b[j] = min(b[j], float(np.min(parts[k][2] @ a[j])))
    return a, b


def _iris_regions(scn, margin, cap, target, rng, sample, deadline=None) -> list[tuple[np.ndarray, np.ndarray]]:
    try:
        from pydrake.geometry.optimization import HPolyhedron, Iris, IrisOptions
    except ImportError:  # pragma: no cover - depends on the installation
        raise InputError("method", "iris", "needs pydrake (pip install drake)") from None
    d_lo, d_hi = _domain(scn)
    parts = _inflated_polytopes(scn, margin, d_lo, d_hi)
    obstacles = [HPolyhedron(a, b) for a, b, _ in parts]
    verts = np.concatenate([vx for _, _, vx in parts]) if parts else np.zeros((0, 3))
    first = np.cumsum([0] + [len(vx) for _, _, vx in parts[:-1]]).astype(np.int64)
    domain = HPolyhedron.MakeBox(d_lo, d_hi)
    options = IrisOptions()
    options.require_sample_point_is_contained = True
    # Two separating-plane/ellipsoid rounds per region: more rounds cost time for no more
    # coverage (`python -m studies.bench_corridors`).
    options.iteration_limit = _IRIS_ITERATIONS
    options.termination_threshold = _IRIS_TERMINATION

    # a candidate's score: a lower bound on its distance to the nearest inflated part and,
    # once regions exist, to the nearest region (a plane's violation bounds the distance)
    def clearance(pts):
        out = np.full(len(pts), np.inf)
        for a, b, _ in parts:
            out = np.minimum(out, np.max(pts @ a.T - b, axis=1))
        return out

    def candidates():
        pts = rng.uniform(d_lo, d_hi, size=(_IRIS_CANDIDATES, 3))
        gap = clearance(pts)
        keep = gap > 0.0
        return pts[keep], gap[keep]

    part_lo = np.array([vx.min(axis=0) for _, _, vx in parts]).reshape(-1, 3)
    part_hi = np.array([vx.max(axis=0) for _, _, vx in parts]).reshape(-1, 3)

    def grow(seed) -> tuple[np.ndarray, np.ndarray]:
        """Iris from ``seed`` with the parts near it, then again with every other part its
        region meets by more than the repair tolerance, until it meets none: a region free of
        every part, as Iris with all parts gives, in less time."""
        box_gap = np.linalg.norm(np.maximum(0.0, np.maximum(part_lo - seed, seed - part_hi)), axis=1)
        given = box_gap < _IRIS_NEAR_M
        while True:
            poly = Iris([obstacles[k] for k in np.flatnonzero(given)], seed, domain, options)
            a, b = np.asarray(poly.A(), dtype=float), np.asarray(poly.b(), dtype=float)
            norms = np.linalg.norm(a, axis=1)
            keep = norms > 1e-12
            a, b = a[keep] / norms[keep, None], b[keep] / norms[keep]
            if given.all():
                return a, b
            # a part is clear when one face has all its vertices outside (else it may meet)
            clear = np.max(np.minimum.reduceat(verts @ a.T, first, axis=0) - b, axis=1) >= -_IRIS_REPAIR_M
            meets = ~given & ~clear
            if not meets.any():
                return a, b
            given |= meets

    regions: list[tuple[np.ndarray, np.ndarray]] = []
    uncovered = np.ones(len(sample), dtype=bool)
    ends = np.stack([scn.gateway, scn.target])
    inside = np.all((ends >= d_lo) & (ends <= d_hi), axis=1) & (clearance(ends) > 0.0)
    forced = [p for p in ends[inside]]
    pts, gap = candidates()
    batches, attempts = 1, 0
    while len(regions) < cap and attempts < _IRIS_ATTEMPTS_PER_REGION * cap:
        _check_deadline(deadline, "the Iris regions")
        if not forced and (len(sample) == 0 or 1.0 - uncovered.mean() >= target):
            break
        if len(pts) == 0 and not forced:
            if batches >= _IRIS_BATCHES:
                break
            pts, gap = candidates()
            for a, b in regions:
                free = ~np.all(pts @ a.T <= b + _CONTAIN_TOL, axis=1)
                pts, gap = pts[free], np.minimum(gap[free], np.max(pts[free] @ a.T - b, axis=1))
            batches += 1
            continue
        if forced:
            # The gateway and the target first: the first and last hops need a region that
            # holds them, and a sampled seed rarely lands on them.
            seed = forced.pop(0)
        else:
            best = int(np.argmax(gap))  # the most open spot, away from covered space, grows most
            seed = pts[best]
            pts, gap = np.delete(pts, best, axis=0), np.delete(gap, best)
        attempts += 1
        try:
            a, b = grow(seed)
        except RuntimeError:
            continue  # IRIS lost the seed point; the next candidate will do
        if not np.all(a @ seed <= b + _CONTAIN_TOL):
            continue
        if parts:
            a, b = _separate(a, b, parts, verts, first)
        regions.append((a, b))
        free = ~np.all(pts @ a.T <= b + _CONTAIN_TOL, axis=1)
        pts, gap = pts[free], gap[free]
        gap = np.minimum(gap, np.max(pts @ a.T - b, axis=1))  # and far from what is covered
        idx = np.flatnonzero(uncovered)
        uncovered[idx[np.all(sample[idx] @ a.T <= b + _CONTAIN_TOL, axis=1)]] = False
    return regions
