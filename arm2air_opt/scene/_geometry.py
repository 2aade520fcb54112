"""Convex obstacles and the exact segment-against-polytope line-of-sight test.

Every obstacle is a convex polytope ``{x : A x <= b}`` with unit-norm rows of ``A``; an
axis-aligned box is the common case. A non-convex building is a union of convex parts.

Line-of-sight convention (decided once, used everywhere): a segment is *blocked* by a
polytope when it passes through the polytope shrunk by ``LOS_TOL_M`` on every face over an
interval of positive length. Grazing a face, an edge or a vertex keeps line of sight, and
so does clipping a corner by less than ``LOS_TOL_M``. Planners that must never graze use
inflated obstacles; the verifier judges the exact geometry.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from .. import _validate as v
from .._errors import ScenarioError

__all__ = ["LOS_TOL_M", "Box", "ConvexPolytope", "Building", "ObstacleSet", "segments_blocked"]

LOS_TOL_M = 1e-6
_PLANE_DEDUP_DECIMALS = 9


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box ``[min, max]`` in metres."""

    min: np.ndarray
    max: np.ndarray

    def __post_init__(self) -> None:
        lo = v.vec3(self.min, "min")
        hi = v.vec3(self.max, "max")
        if np.any(hi <= lo):
            raise ScenarioError("max", hi.tolist(), f"must exceed min {lo.tolist()} on every axis")
        object.__setattr__(self, "min", lo)
        object.__setattr__(self, "max", hi)

    @cached_property
    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)`` with ``A`` of shape (6, 3), unit rows, and ``b`` of shape (6,)."""
        eye = np.eye(3)
        return np.vstack([eye, -eye]), np.concatenate([self.max, -self.min])

    @cached_property
    def vertices(self) -> np.ndarray:
        """The 8 corners, shape (8, 3)."""
        corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
        return self.min + corners * (self.max - self.min)

    @property
    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        return self.min, self.max

    @property
    def volume(self) -> float:
        return float(np.prod(self.max - self.min))

    def to_json(self) -> dict:
        return {"box": {"min": self.min.tolist(), "max": self.max.tolist()}}

    __eq__ = v.dataclass_eq
    __hash__ = object.__hash__


@dataclass(frozen=True, eq=False)
class ConvexPolytope:
    """The convex hull of ``vertices`` (shape (V, 3), metres).

    Only hull vertices are kept, sorted lexicographically, so that a polytope written to a
    file and read back is the same polytope, vertex for vertex.
    """

    vertices: np.ndarray

    def __post_init__(self) -> None:
        pts = v.array(self.vertices, "vertices", (None, 3))
        if len(pts) < 4:
            raise ScenarioError("vertices", pts.tolist(), "needs at least 4 points")
        try:
            hull = ConvexHull(pts)
        except QhullError:
            raise ScenarioError("vertices", pts.tolist(), "is degenerate: spans no volume") from None
        extent = float(np.max(np.ptp(pts, axis=0)))
        if hull.volume <= 1e-9 * extent**3:
            raise ScenarioError("vertices", pts.tolist(), "is degenerate: zero volume")
        kept = pts[hull.vertices]
        kept = kept[np.lexsort(kept.T[::-1])]
        kept.setflags(write=False)
        object.__setattr__(self, "vertices", kept)
        object.__setattr__(self, "_hull", hull)

    @classmethod
    def _from_facets(cls, vertices: np.ndarray, a: np.ndarray, b: np.ndarray) -> "ConvexPolytope":
        """The polytope of hull ``vertices`` (sorted, read-only) whose facet planes ``(a, b)``
        the caller has checked against them (the compact scenario file): no qhull until
        ``volume`` or ``triangles`` is asked for."""
        out = object.__new__(cls)
        object.__setattr__(out, "vertices", vertices)
        out.__dict__["halfspaces"] = (a, b)
        return out

    @cached_property
    def _hull(self):
        return ConvexHull(self.vertices)  # only for a polytope made by _from_facets

    @cached_property
    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, b)``: one unit-norm row per distinct facet plane (qhull triangulates faces)."""
        eq = self._hull.equations  # n . x + c <= 0 inside, n of unit length
        _, first = np.unique(np.round(eq, _PLANE_DEDUP_DECIMALS), axis=0, return_index=True)
        eq = eq[np.sort(first)]
        return eq[:, :3].copy(), -eq[:, 3].copy()

    @property
    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @property
    def volume(self) -> float:
        return float(self._hull.volume)

    @cached_property
    def triangles(self) -> np.ndarray:
        """Outward-oriented surface triangles, shape (T, 3, 3)."""
        hull = self._hull
        tri = hull.points[hull.simplices]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        flip = np.einsum("ij,ij->i", normals, hull.equations[:, :3]) < 0
        tri[flip] = tri[flip][:, [0, 2, 1]]
        return tri

    def to_json(self) -> dict:
        return {"vertices": self.vertices.tolist()}

    __eq__ = v.dataclass_eq
    __hash__ = object.__hash__


Part = Box | ConvexPolytope


def box_triangles(box: Box) -> np.ndarray:
    """The 12 outward-oriented surface triangles of a box, shape (12, 3, 3)."""
    return boxes_triangles(box.min[None], box.max[None])[0]


@lru_cache(maxsize=1)
def _unit_cube_triangles() -> np.ndarray:
    """The unit cube's 12 outward triangles (12, 3, 3): every box's are an axis scaling of
    them, which keeps the orientation."""
    corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T.astype(float)
    return ConvexPolytope(corners).triangles


def boxes_triangles(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(K, 12, 3, 3) outward surface triangles of K boxes [lo, hi] (each (K, 3)), vectorised."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    return lo[:, None, None, :] + _unit_cube_triangles()[None] * (hi - lo)[:, None, None, :]


def part_triangles(part: Part) -> np.ndarray:
    return box_triangles(part) if isinstance(part, Box) else part.triangles


def part_footprint(part: Part) -> np.ndarray:
    """The counter-clockwise xy outline of a part, shape (K, 2)."""
    if isinstance(part, Box):
        (x0, y0), (x1, y1) = part.min[:2], part.max[:2]
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    xy = part.vertices[:, :2]
    return xy[ConvexHull(xy).vertices]  # scipy orders 2D hull vertices counter-clockwise


@dataclass(frozen=True, eq=False)
class Building:
    """One building: a union of convex parts (a single part for a convex building)."""

    parts: tuple[Part, ...]
    name: str = ""

    def __post_init__(self) -> None:
        parts = tuple(self.parts)
        if not parts:
            raise ScenarioError("parts", [], "a building needs at least one part")
        for i, part in enumerate(parts):
            if not isinstance(part, (Box, ConvexPolytope)):
                raise ScenarioError(f"parts[{i}]", part, "must be a Box or ConvexPolytope")
        object.__setattr__(self, "parts", parts)
        object.__setattr__(self, "name", v.text(self.name, "name"))

    @classmethod
    def box(cls, lo, hi, name: str = "") -> "Building":
        return cls((Box(lo, hi),), name)

    @property
    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        lows, highs = zip(*(p.aabb for p in self.parts))
        return np.min(lows, axis=0), np.max(highs, axis=0)

    @property
    def height(self) -> float:
        return float(self.aabb[1][2])

    def contains(self, point, tol: float = LOS_TOL_M) -> bool:
        """True when ``point`` lies strictly inside a part (deeper than ``tol``)."""
        return bool(self._packed.building_containing(point, -tol)[0] >= 0)

    @cached_property
    def _packed(self) -> "ObstacleSet":
        return ObstacleSet.from_buildings((self,))

    __eq__ = v.dataclass_eq
    __hash__ = object.__hash__


@dataclass(frozen=True, eq=False)
class ObstacleSet:
    """All convex parts of a scenario packed for vectorised tests.

    ``a`` (P, F, 3) and ``b`` (P, F) hold each part's half-spaces, padded with the always
    true row ``0 . x <= 1``; ``building_of_part`` (P,) maps parts to building indices.
    """

    a: np.ndarray
    b: np.ndarray
    aabb_min: np.ndarray
    aabb_max: np.ndarray
    building_of_part: np.ndarray
    n_buildings: int

    @classmethod
    def from_buildings(cls, buildings: tuple[Building, ...]) -> "ObstacleSet":
        parts = [(i, part) for i, bld in enumerate(buildings) for part in bld.parts]
        n_faces = max((len(p.halfspaces[1]) for _, p in parts), default=1)
        a = np.zeros((len(parts), n_faces, 3))
        b = np.ones((len(parts), n_faces))
        lo = np.zeros((len(parts), 3))
        hi = np.zeros((len(parts), 3))
        for k, (_, part) in enumerate(parts):
            pa, pb = part.halfspaces
            a[k, : len(pb)] = pa
            b[k, : len(pb)] = pb
            lo[k], hi[k] = part.aabb
        owner = np.array([i for i, _ in parts], dtype=np.int64)
        return cls(a, b, lo, hi, owner, len(buildings))

    @property
    def n_parts(self) -> int:
        return len(self.b)

    def building_containing(self, points, grow: float = -LOS_TOL_M) -> np.ndarray:
        """(M,) index of a building whose part, grown by ``grow`` metres on every face,
        holds each of the (M, 3) points strictly inside; -1 where none does. The default
        (shrunk by the LoS tolerance) makes a point on a face count as outside."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        found = np.full(len(pts), -1, dtype=np.int64)
        # parts in chunks: (M, parts) temporaries of at most ~_PAIRS_PER_CHUNK values
        step = max(1, _PAIRS_PER_CHUNK // max(len(pts), 1))
        for lo in range(0, self.n_parts, step):
            a, b = self.a[lo:lo + step], self.b[lo:lo + step]
            # face by face over the (point, part) pairs still inside all faces so far: most
            # pairs leave at the first faces, so this costs a few faces' work, not F
            m, p = np.nonzero(pts @ a[:, 0].T < b[None, :, 0] + grow)
            for f in range(1, a.shape[1]):
                keep = np.einsum("ij,ij->i", pts[m], a[p, f]) < b[p, f] + grow
                m, p = m[keep], p[keep]
            # pairs come sorted by point, then part: the first of each point is its lowest part
            m, first = np.unique(m, return_index=True)
            new = found[m] < 0
            found[m[new]] = self.building_of_part[lo + p[first[new]]]
        return found


# Pairs (segment, part) handled per vectorised chunk: bounds temporary memory to ~100 MB.
_PAIRS_PER_CHUNK = 200_000
_SEGMENTS_PER_BROADPHASE_CHUNK = 8_192


def segments_blocked(
    starts: np.ndarray, ends: np.ndarray, obstacles: ObstacleSet, tol: float = LOS_TOL_M
) -> tuple[np.ndarray, np.ndarray]:
    """Which segments are blocked, and by which building.

    Args:
        starts, ends: segment endpoints, shape (S, 3), metres.
        obstacles: the packed obstacle set.
        tol: shrink of every face (metres) before the test; see the module docstring.

    Returns:
        ``(segment_index, building_index)``: int arrays of equal length listing every
        (segment, building) pair where the building blocks the segment, sorted, unique.
    """
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    ends = np.asarray(ends, dtype=float).reshape(-1, 3)
    if obstacles.n_parts == 0 or len(starts) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    seg_idx, part_idx = _broadphase(starts, ends, obstacles, tol)
    hits = np.zeros(len(seg_idx), dtype=bool)
    for lo in range(0, len(seg_idx), _PAIRS_PER_CHUNK):
        sl = slice(lo, lo + _PAIRS_PER_CHUNK)
        hits[sl] = _clip_test(
            starts[seg_idx[sl]], ends[seg_idx[sl]], obstacles.a[part_idx[sl]],
            obstacles.b[part_idx[sl]], tol,
        )
    pairs = np.stack([seg_idx[hits], obstacles.building_of_part[part_idx[hits]]], axis=1)
    if len(pairs) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    pairs = np.unique(pairs, axis=0)
    return pairs[:, 0], pairs[:, 1]


def _broadphase(starts, ends, obstacles: ObstacleSet, tol: float):
    """Candidate (segment, part) pairs whose bounding boxes overlap."""
    seg_out, part_out = [], []
    box_lo = obstacles.aabb_min + tol
    box_hi = obstacles.aabb_max - tol
    for lo in range(0, len(starts), _SEGMENTS_PER_BROADPHASE_CHUNK):
        p = starts[lo : lo + _SEGMENTS_PER_BROADPHASE_CHUNK]
        q = ends[lo : lo + _SEGMENTS_PER_BROADPHASE_CHUNK]
        seg_lo = np.minimum(p, q)
        seg_hi = np.maximum(p, q)
        # only the parts that meet the chunk's own bounding box (a city is large, a chain is not)
        near = np.flatnonzero(np.all((seg_hi.max(axis=0) > box_lo) & (seg_lo.min(axis=0) < box_hi), axis=1))
        # x first over all pairs, then y and z over the pairs left: most pairs leave at x, and
        # this avoids the (segments, parts, 3) temporaries
        s, k = np.nonzero((seg_hi[:, None, 0] > box_lo[near, 0]) & (seg_lo[:, None, 0] < box_hi[near, 0]))
        for axis in (1, 2):
            part = near[k]
            keep = (seg_hi[s, axis] > box_lo[part, axis]) & (seg_lo[s, axis] < box_hi[part, axis])
            s, k = s[keep], k[keep]
        seg_out.append(s + lo)
        part_out.append(near[k])
    return np.concatenate(seg_out), np.concatenate(part_out)


def _clip_test(p, q, a, b, tol) -> np.ndarray:
    """Cyrus-Beck clipping of segments p->q against shrunk polytopes, all shape-batched.

    p, q: (C, 3); a: (C, F, 3); b: (C, F). Returns (C,) bool: overlap of positive length.
    """
    d = q - p
    num = (b - tol) - np.einsum("cfk,ck->cf", a, p)  # a.(p + s d) <= b - tol  <=>  s den <= num
    den = np.einsum("cfk,ck->cf", a, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / den
    entering = den < 0
    leaving = den > 0
    s_lo = np.max(np.where(entering, ratio, 0.0), axis=1, initial=0.0)
    s_hi = np.min(np.where(leaving, ratio, 1.0), axis=1, initial=1.0)
    parallel_outside = np.any((den == 0) & (num < 0), axis=1)
    return (s_lo < s_hi) & ~parallel_outside
