"""Free-space convex corridors: convex regions covering the free space of a scenario.

The refinement assigns each hop (segment x_i -> x_{i+1}) one convex region; with both
endpoints inside it, the segment cannot cross a building. This module builds the regions
and records which of them overlap.

Free space is the workspace box with heights restricted to the altitude corridor
[z_min, z_max], minus every building part inflated by ``margin_m``: a Box grows by
``margin_m`` on each face, a ConvexPolytope has every face plane shifted outward by
``margin_m`` (a superset of the true offset, so inflation never under-protects). The
default margin is the scenario's line-of-sight clearance plus ``SOLVER_PAD_M``: the verifier
grows the buildings the same way by the clearance, so the corridor model is the verifier's
geometry, with a 1 mm pad that absorbs the solvers' feasibility tolerances (IPOPT and the
mixed-integer backends may place a point up to ~1e-4 m outside its region).

Two decompositions:

- ``"boxes"`` (cities of axis-aligned Box parts): exact. The grid is coordinate-compressed
  from the domain bounds and the inflated boxes' faces, so each cell is wholly free or
  wholly occupied; every free cell is covered by maximal free boxes grown from seed cells.
  Where that one grid would be too large (its cells are the product of the distinct face
  coordinates, ``_boxes._MAX_GRID_CELLS``), the reach box is split into tiles that each get
  their own grid and the tiles' boxes are regrown across the cuts (``_tiles``); the
  ``decomposition`` field says which ran (``"grid"`` or ``"tiled"``).
- ``"iris"`` (any convex parts): Drake's IRIS grown from greedy seeds until a measured
  coverage target is met. Regions are free by IRIS's separating planes; coverage is partial.

Coverage is the fraction of a fixed-seed uniform sample of free points that lies in the union
of the regions, measured for IRIS, for the tiled boxes and for a capped box set; the full
single-grid box decomposition covers every free cell by construction (coverage 1, which the
tests measure).
"""

from __future__ import annotations

import math
import threading
import time
import weakref
from dataclasses import dataclass
from numbers import Integral

import numpy as np

from .. import _validate as v
from .._errors import InputError, ScenarioError
from ..scene._geometry import Box, ObstacleSet
from ..scene._scenario import Scenario
from ._boxes import _inflated_boxes
from ._iris import _IRIS_MAX_REGIONS, _endpoint_boxes, _iris_regions
from ._regions import (
    _CONTAIN_TOL,
    _chebyshev,
    _contains,
    _covered_fraction,
    _domain,
    _in_any_box,
    _near_parts,
    _pad,
    _polytope_adjacency,
    _touching,
)
from ._tiles import box_decomposition

__all__ = [
    "SOLVER_PAD_M",
    "COVERAGE_SAMPLES", "COVERAGE_SEED", "Corridors", "corridors_from_boxes",
    "corridors_from_halfspaces", "coverage_sample", "free_space_corridors",
]

COVERAGE_SAMPLES = 20_000   # uniform draws in the domain before rejecting occupied points
COVERAGE_SEED = 20_240_601  # fixed: coverage figures are comparable run to run
METHODS = ("auto", "boxes", "iris")
KINDS = ("boxes", "iris")
# which decomposition built the regions, by kind (None: regions given by hand)
DECOMPOSITIONS = {"boxes": ("grid", "tiled"), "iris": ("iris",)}

SOLVER_PAD_M = 1e-3         # m: corridors keep this much beyond the clearance (see the docstring)

# scenario -> {(method, margin_m, max_regions, coverage_target): Corridors}
_CACHE: "weakref.WeakKeyDictionary[Scenario, dict]" = weakref.WeakKeyDictionary()
_CACHE_LOCK = threading.Lock()      # solves of one scenario may run in several threads


def _input_array(value, field: str, shape) -> np.ndarray:
    """``_validate.array`` raising InputError (corridors are not part of a scenario)."""
    try:
        return v.array(value, field, shape)
    except ScenarioError as exc:
        raise InputError(exc.field, exc.value, exc.problem) from None


@dataclass(frozen=True, eq=False)
class Corridors:
    """R convex regions ``{x : A[r] x <= b[r]}`` covering the free space, and their overlaps.

    ``A`` (R, F, 3) holds unit-row normals, padded with ``0 . x <= 1``; ``b`` (R, F) in
    metres. ``adjacent`` (R, R) is True where two regions share a point (touching faces
    count), symmetric with a True diagonal. ``lo``/``hi`` (R, 3) are the box bounds when
    ``kind == "boxes"`` and None otherwise. ``coverage`` is the measured fraction of free
    volume inside the union (NaN when built without a scenario to measure against).
    ``decomposition`` names how ``free_space_corridors`` built them: ``"grid"`` (the exact
    single-grid box decomposition), ``"tiled"`` (the box decomposition tile by tile, for cities
    too large for one grid) or ``"iris"``; None for regions given by hand.
    """

    A: np.ndarray
    b: np.ndarray
    adjacent: np.ndarray
    kind: str
    margin_m: float
    lo: np.ndarray | None
    hi: np.ndarray | None
    coverage: float
    build_time_s: float
    decomposition: str | None = None

    def __post_init__(self) -> None:
        a = _input_array(self.A, "A", (None, None, 3))
        r, f = a.shape[:2]
        if f < 1:
            raise InputError("A", a.shape, "needs at least one face row per region")
        b = _input_array(self.b, "b", (r, f))
        norms = np.linalg.norm(a, axis=2)
        padding = norms == 0.0
        if np.any(~padding & (np.abs(norms - 1.0) > 1e-9)):
            raise InputError("A", a.shape, "rows must have unit norm (or be 0 padding rows)")
        if np.any(padding & (b < 0.0)):
            raise InputError("b", b.tolist(), "a padding row 0 . x <= b needs b >= 0")
        adj = np.array(self.adjacent)
        if adj.dtype != bool or adj.shape != (r, r):
            raise InputError("adjacent", adj.shape, f"must be a bool array of shape ({r}, {r})")
        if not np.array_equal(adj, adj.T) or not np.all(np.diag(adj)):
            raise InputError("adjacent", adj.tolist(), "must be symmetric with a True diagonal")
        adj.setflags(write=False)
        kind = self.kind
        if not isinstance(kind, str) or kind not in KINDS:
            raise InputError("kind", kind, f"must be one of {list(KINDS)}")
        margin = _margin(self.margin_m)
        if kind == "boxes":
            if self.lo is None or self.hi is None:
                raise InputError("lo", self.lo, 'box bounds are required when kind == "boxes"')
            lo = _input_array(self.lo, "lo", (r, 3))
            hi = _input_array(self.hi, "hi", (r, 3))
            if np.any(hi <= lo):
                raise InputError("hi", hi.tolist(), "must exceed lo on every axis")
            eye = np.eye(3)
            if f != 6 or not np.array_equal(a, np.broadcast_to(np.vstack([eye, -eye]), a.shape)) \
                    or not np.allclose(b, np.hstack([hi, -lo]), rtol=0.0, atol=1e-12):
                raise InputError("b", b.tolist(), "box regions need A = [I; -I] and b = [hi; -lo]")
        else:
            if self.lo is not None or self.hi is not None:
                raise InputError("lo", self.lo, 'box bounds are only given when kind == "boxes"')
            lo = hi = None
        if self.decomposition is not None and self.decomposition not in DECOMPOSITIONS[kind]:
            raise InputError("decomposition", self.decomposition,
                             f"must be None or one of {list(DECOMPOSITIONS[kind])} when kind == {kind!r}")
        if isinstance(self.coverage, bool) or not isinstance(self.coverage, (int, float, np.floating)):
            raise InputError("coverage", self.coverage, "must be a number")
        coverage = float(self.coverage)
        if not (math.isnan(coverage) or 0.0 <= coverage <= 1.0):
            raise InputError("coverage", coverage, "must lie in [0, 1] (or be NaN: not measured)")
        try:
            build_time = v.non_negative(self.build_time_s, "build_time_s")
        except ScenarioError as exc:
            raise InputError(exc.field, exc.value, exc.problem) from None
        for name, value in (("A", a), ("b", b), ("adjacent", adj), ("kind", kind), ("margin_m", margin),
                            ("lo", lo), ("hi", hi), ("coverage", coverage), ("build_time_s", build_time)):
            object.__setattr__(self, name, value)

    @property
    def n_regions(self) -> int:
        return len(self.b)

    def contains(self, points, tol: float = _CONTAIN_TOL) -> np.ndarray:
        """(P, R) bool: point p lies in region r, faces grown by ``tol`` metres. points (P, 3)."""
        pts = _points(points, "points")
        return _contains(self.A, self.b, self.lo, self.hi, pts, tol)

    def containing(self, point, tol: float = _CONTAIN_TOL) -> np.ndarray:
        """Indices of the regions that hold ``point`` (3,); empty when none does (e.g. a
        gateway closer than ``margin_m`` to a building)."""
        pts = _points(point, "point")
        if len(pts) != 1:
            raise InputError("point", np.asarray(point).tolist(), "must be one point of shape (3,)")
        return np.flatnonzero(self.contains(pts, tol)[0])

    def touching_mask(self, starts, ends) -> np.ndarray:
        """(S, R) bool: segment s passes through region r over an interval of positive
        length (Cyrus-Beck clipping, batched). starts, ends (S, 3) metres. A segment of
        zero length touches the regions that contain its point."""
        p = _points(starts, "starts")
        q = _points(ends, "ends")
        if p.shape != q.shape:
            raise InputError("ends", q.shape, f"must match the shape of starts {p.shape}")
        return _touching(self.A, self.b, p, q)

    def regions_touching(self, starts, ends) -> list[np.ndarray]:
        """For each of the S segments, the sorted indices of the regions it passes through
        over positive length (see :meth:`touching_mask`)."""
        return [np.flatnonzero(row) for row in self.touching_mask(starts, ends)]

    def chebyshev_center(self, r) -> tuple[np.ndarray, float]:
        """Centre (3,) and radius (m) of the largest ball inside region ``r`` (an LP)."""
        if isinstance(r, bool) or not isinstance(r, Integral) or not 0 <= int(r) < self.n_regions:
            raise InputError("r", r, f"must be a region index in [0, {self.n_regions})")
        centre, radius = _chebyshev(self.A[int(r)], self.b[int(r)])
        if centre is None:
            raise InputError("r", r, "region is empty: it has no interior point")
        return centre, radius


# ------------------------------------------------------------------ public builders

def free_space_corridors(scn: Scenario, *, method: str = "auto", margin_m: float | None = None,
                         max_regions: int | None = None, coverage_target: float = 0.95,
                         rng: np.random.Generator | None = None, deadline: float | None = None) -> Corridors:
    """Convex regions covering the free space of ``scn`` (see the module docstring).

    Args:
        method: ``"boxes"`` (exact, Box parts only), ``"iris"`` (any convex parts, needs
            pydrake) or ``"auto"`` (boxes when every part is a Box, else iris).
        margin_m: inflation of every building part (m); None: the scenario's
            ``clearance_m + SOLVER_PAD_M``, the geometry the verifier judges.
        max_regions: cap on the region count. Boxes: None keeps every maximal box (the
            largest are kept first when capped, and coverage drops below 1). Iris: None
            means 60.
        coverage_target: iris stops seeding once the measured coverage reaches it.
        rng: draws iris seed candidates; None uses a fixed seed. Results are cached per
            scenario object and (method, margin_m, max_regions, coverage_target) unless an
            explicit ``rng`` is given to the iris method.
        deadline: a ``time.perf_counter()`` instant; past it the build stops with
            ``DeadlineExceeded`` (nothing is cached).

    Only the space a chain can reach is decomposed (the bounding box of the spheroid
    |x - g| + |x - t| <= (N+1) r_max, inside the workspace and the altitude corridor).
    """
    if not isinstance(scn, Scenario):
        raise InputError("scn", scn, "must be a Scenario")
    if not isinstance(method, str) or method not in METHODS:
        raise InputError("method", method, f"must be one of {list(METHODS)}")
    margin = scn.clearance_m + SOLVER_PAD_M if margin_m is None else _margin(margin_m)
    if max_regions is not None and (isinstance(max_regions, bool) or not isinstance(max_regions, Integral)
                                    or max_regions < 1):
        raise InputError("max_regions", max_regions, "must be None or an integer >= 1")
    if isinstance(coverage_target, bool) or not isinstance(coverage_target, (int, float)) \
            or not 0.0 < coverage_target <= 1.0:
        raise InputError("coverage_target", coverage_target, "must be a number in (0, 1]")
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InputError("rng", rng, "must be a numpy.random.Generator or None")
    all_boxes = all(isinstance(p, Box) for bld in scn.buildings for p in bld.parts)
    if method == "auto":
        method = "boxes" if all_boxes else "iris"
    if method == "boxes" and not all_boxes:
        bad = next(f"buildings[{i}].parts[{k}]" for i, bld in enumerate(scn.buildings)
                   for k, p in enumerate(bld.parts) if not isinstance(p, Box))
        raise InputError("method", method, f"needs every part to be a Box ({bad} is not); use 'iris'")

    key = (method, margin, None if max_regions is None else int(max_regions), float(coverage_target))
    cacheable = method == "boxes" or rng is None
    with _CACHE_LOCK:
        per_scn = _CACHE.setdefault(scn, {})
        if cacheable and key in per_scn:
            return per_scn[key]
    t0 = time.perf_counter()
    if method == "boxes":
        d_lo, d_hi = _domain(scn)
        lo, hi, decomposition = box_decomposition(d_lo, d_hi, *_inflated_boxes(scn, margin, d_lo, d_hi), deadline)
        # The single grid's maximal boxes cover every free cell (tests measure it): coverage 1
        # without the sample, which would cost half the build; tiled and capped sets are measured.
        capped = max_regions is not None and len(lo) > max_regions
        if capped:
            lo, hi = lo[:max_regions], hi[:max_regions]
        exact = decomposition == "grid" and not capped
        out = _boxes_corridors(lo, hi, margin, _EXACT if exact else coverage_sample(scn, margin), t0, decomposition)
    else:
        sample = coverage_sample(scn, margin)
        rng = np.random.default_rng(COVERAGE_SEED + 1) if rng is None else rng
        cap = _IRIS_MAX_REGIONS if max_regions is None else int(max_regions)
        regions = _iris_regions(scn, margin, cap, float(coverage_target), rng, sample, deadline)
        regions += _endpoint_boxes(scn, margin, regions)
        out = _polytope_corridors(regions, margin, sample, t0, "iris")
    if cacheable:
        with _CACHE_LOCK:           # two threads that built the same corridors keep the first
            out = per_scn.setdefault(key, out)
    return out


def corridors_from_boxes(lo, hi, *, margin_m: float = 0.0, scenario: Scenario | None = None) -> Corridors:
    """Box regions ``[lo[r], hi[r]]`` (each (R, 3), metres), e.g. a hand-built L-shaped
    corridor. Coverage is measured against ``scenario`` when given, else NaN."""
    t0 = time.perf_counter()
    lo = _input_array(lo, "lo", (None, 3))
    hi = _input_array(hi, "hi", (len(lo), 3))
    margin = _margin(margin_m)
    sample = None if scenario is None else coverage_sample(_scenario(scenario), margin)
    return _boxes_corridors(lo, hi, margin, sample, t0)


def corridors_from_halfspaces(regions, *, margin_m: float = 0.0,
                              scenario: Scenario | None = None) -> Corridors:
    """General convex regions from a sequence of ``(A_r (F_r, 3), b_r (F_r,))`` pairs;
    rows are normalised to unit length. ``kind`` is ``"iris"`` (general polytopes)."""
    t0 = time.perf_counter()
    checked = []
    for r, pair in enumerate(regions):
        if not isinstance(pair, (tuple, list)) or len(pair) != 2:
            raise InputError(f"regions[{r}]", pair, "must be a pair (A, b)")
        a = _input_array(pair[0], f"regions[{r}].A", (None, 3))
        b = _input_array(pair[1], f"regions[{r}].b", (len(a),))
        norms = np.linalg.norm(a, axis=1)
        if len(a) == 0 or np.any(norms == 0.0):
            raise InputError(f"regions[{r}].A", a.tolist(), "needs at least one row, none of them zero")
        checked.append((a / norms[:, None], b / norms))
    margin = _margin(margin_m)
    sample = None if scenario is None else coverage_sample(_scenario(scenario), margin)
    return _polytope_corridors(checked, margin, sample, t0)


def coverage_sample(scn: Scenario, margin_m: float, n: int = COVERAGE_SAMPLES,
                    seed: int = COVERAGE_SEED) -> np.ndarray:
    """(M, 3) free points: ``n`` uniform draws in the domain (workspace x, y; altitude
    corridor z; cut to the space a chain can reach) minus those strictly inside a part
    inflated by ``margin_m``. M <= n."""
    scn = _scenario(scn)
    margin = _margin(margin_m)
    try:
        n = v.integer(n, "n", minimum=1)
        seed = v.integer(seed, "seed", minimum=0)
    except ScenarioError as exc:
        raise InputError(exc.field, exc.value, exc.problem) from None
    lo, hi = _domain(scn)
    pts = np.random.default_rng(seed).uniform(lo, hi, size=(n, 3))
    near = _near_parts(scn, margin, lo, hi)
    if len(near) and all(isinstance(p, Box) for bld in scn.buildings for p in bld.parts):
        # a Box part inflated by the margin is its bounding box grown by it: three interval
        # tests instead of the general face-by-face test (a tenth of the time on big cities)
        obs = scn.obstacles
        pts = pts[~_in_any_box(pts, obs.aabb_min[near] - margin, obs.aabb_max[near] + margin, strict=True)]
    elif len(near):
        obs = scn.obstacles
        local = ObstacleSet(obs.a[near], obs.b[near], obs.aabb_min[near], obs.aabb_max[near],
                            obs.building_of_part[near], obs.n_buildings)
        pts = pts[local.building_containing(pts, grow=margin) < 0]
    return pts


# ------------------------------------------------------------------ validation helpers

def _margin(value) -> float:
    try:
        return v.non_negative(value, "margin_m")
    except ScenarioError as exc:
        raise InputError(exc.field, exc.value, exc.problem) from None


def _scenario(scn) -> Scenario:
    if not isinstance(scn, Scenario):
        raise InputError("scenario", scn, "must be a Scenario")
    return scn


def _points(points, field: str) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1:
        pts = pts[None]
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise InputError(field, pts.shape, "must be finite points of shape (P, 3) or (3,)")
    return pts


# ------------------------------------------------------------------ Corridors from region lists


_EXACT = object()       # the sample argument of a box set known to cover all free space


_ADJ_ROWS = 2_000_000     # (box, box) pairs per chunk of the box adjacency (~6 MB per mask)


def _box_adjacency(lo, hi) -> np.ndarray:
    """(R, R) bool: closed boxes share a point (overlap on every axis), built in row chunks so
    that thousands of boxes need no (R, R, 3) temporary."""
    r = len(lo)
    adj = np.zeros((r, r), dtype=bool)
    step = max(1, _ADJ_ROWS // max(r, 1))
    for s in range(0, r, step):
        bl, bh = lo[s : s + step], hi[s : s + step]
        adj[s : s + step] = np.all((bl[:, None] <= hi[None] + _CONTAIN_TOL) & (lo[None] <= bh[:, None] + _CONTAIN_TOL),
                                   axis=2)
    return adj


def _boxes_corridors(lo, hi, margin, sample, t0, decomposition: str | None = None) -> Corridors:
    eye = np.eye(3)
    a = np.broadcast_to(np.vstack([eye, -eye]), (len(lo), 6, 3)).copy()
    b = np.hstack([hi, -lo])
    adj = _box_adjacency(lo, hi)  # closed intervals overlap on every axis <=> the boxes share a point
    coverage = 1.0 if sample is _EXACT else _covered_fraction(a, b, lo, hi, sample)
    return Corridors(a, b, adj, "boxes", margin, lo, hi, coverage, time.perf_counter() - t0, decomposition)


def _polytope_corridors(regions, margin, sample, t0, decomposition: str | None = None) -> Corridors:
    a, b = _pad(regions)
    adj = _polytope_adjacency(regions)
    coverage = _covered_fraction(a, b, None, None, sample)
    return Corridors(a, b, adj, "iris", margin, None, None, coverage, time.perf_counter() - t0, decomposition)
