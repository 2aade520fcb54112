"""A scenario's building parts grown by a margin, for the free-hop polytopes (``_hop_regions``).

A box grows by the margin on every face; a convex polytope has every face plane shifted out by
it (its vertices found by a half-space intersection, about 1.5 ms a part). Only the parts near
the hops asked about are grown, each once: a city of thousands of polytope buildings would
otherwise spend seconds growing parts no hop comes near (3.8 s for 2,560 tiled Delft
buildings). Shifted faces can move a sharp vertex further than the margin, so the parts are
first chosen by their own bounding boxes grown by ``_PREFILTER`` margins (as the corridors'
Iris does), then by the grown parts' own boxes.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass

import numpy as np
from scipy.spatial import HalfspaceIntersection

from ..scene._geometry import Box
from ..scene._scenario import Scenario

__all__ = ["GrownParts", "grown_parts_near"]

_PREFILTER = 20.0   # x margin: how far past its box a grown polytope may reach


@dataclass(frozen=True, eq=False)
class GrownParts:
    """Building parts grown by ``margin_m``, padded for vectorised separating-axis tests:
    vertices (P, V, 3) (padding repeats the first), face normals (P, F, 3) and edge directions
    (P, E, 3) (padding zeros), bounding boxes (P, 3); ``index`` (P,): each part's place in the
    scenario's parts (buildings in order, their parts in order)."""

    verts: np.ndarray
    normals: np.ndarray
    edges: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    box: np.ndarray         # (P,) whether the part is a box (the bounding box is the part)
    margin_m: float
    index: np.ndarray

    @property
    def n(self) -> int:
        return len(self.verts)


def _grown_polytope(a: np.ndarray, b: np.ndarray, vertices: np.ndarray, margin: float):
    """Vertices and edge directions of ``{a x <= b + margin}`` (unit rows a)."""
    centre = vertices.mean(axis=0)
    hull = HalfspaceIntersection(np.hstack([a, -(b + margin)[:, None]]), centre)
    verts = np.unique(np.round(hull.intersections, 9), axis=0)
    # Edges lie on two face planes: their directions are among the normals' cross products.
    i, j = np.triu_indices(len(a), 1)
    edges = np.cross(a[i], a[j])
    length = np.linalg.norm(edges, axis=1)
    edges = edges[length > 1e-6] / length[length > 1e-6, None]
    return verts, np.unique(np.round(edges * np.where(edges[:, :1] < 0, -1.0, 1.0), 9), axis=0)


def _pad(rows, repeat_first: bool) -> np.ndarray:
    width = max((len(r) for r in rows), default=1)
    out = np.zeros((len(rows), width, 3))
    for k, r in enumerate(rows):
        out[k, :len(r)] = r
        if repeat_first:
            out[k, len(r):] = r[0]
    return out


class _Store:
    """One scenario's parts: the grown ones so far, each grown on first demand (boxes all at
    once, vectorised, where every part is a box)."""

    def __init__(self, scenario: Scenario, margin: float):
        self.parts = [p for bld in scenario.buildings for p in bld.parts]
        self.margin = margin
        self.box = np.array([isinstance(p, Box) for p in self.parts], dtype=bool)
        obs = scenario.obstacles
        reach = np.where(self.box, margin, _PREFILTER * margin)[:, None]
        self.reach_lo, self.reach_hi = obs.aabb_min - reach, obs.aabb_max + reach     # (P, 3)
        self.grown: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.lock = threading.Lock()
        self.all_boxes = None
        if len(self.parts) and self.box.all():
            lo, hi = obs.aabb_min - margin, obs.aabb_max + margin
            corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, -1).T
            verts = lo[:, None] + corners[None] * (hi - lo)[:, None]
            self.all_boxes = (verts, lo, hi)

    def near(self, lo: np.ndarray, hi: np.ndarray) -> GrownParts:
        """The grown parts that meet any of the boxes [lo, hi] ((H, 3) each)."""
        if not self.parts:
            return _empty(self.margin)
        meets = np.any(np.all(self.reach_lo[None] < hi[:, None], axis=2)
                       & np.all(self.reach_hi[None] > lo[:, None], axis=2), axis=0)      # (P,)
        index = np.flatnonzero(meets)
        if self.all_boxes is not None:
            verts, g_lo, g_hi = (a[index] for a in self.all_boxes)
            eye = np.broadcast_to(np.eye(3), (len(index), 3, 3)).copy()
            return GrownParts(verts, eye, eye.copy(), g_lo, g_hi, np.ones(len(index), dtype=bool),
                              self.margin, index)
        with self.lock:
            for k in index:
                if k not in self.grown:
                    self.grown[int(k)] = self._grow(self.parts[k])
            rows = [self.grown[int(k)] for k in index]
        if not rows:
            return _empty(self.margin)
        v = _pad([r[0] for r in rows], True)
        g_lo, g_hi = v.min(axis=1), v.max(axis=1)
        # the prefilter's boxes over-reach: keep the parts whose grown boxes meet a hop's box
        keep = np.any(np.all(g_lo[None] < hi[:, None], axis=2) & np.all(g_hi[None] > lo[:, None], axis=2), axis=0)
        normals, edges = _pad([r[1] for r in rows], False), _pad([r[2] for r in rows], False)
        return GrownParts(v[keep], normals[keep], edges[keep], g_lo[keep], g_hi[keep], self.box[index][keep],
                          self.margin, index[keep])

    def _grow(self, part):
        a, b = part.halfspaces
        if isinstance(part, Box):
            return Box(part.min - self.margin, part.max + self.margin).vertices, a, np.eye(3)
        v, e = _grown_polytope(a, b, part.vertices, self.margin)
        return v, a, e


def _empty(margin: float) -> GrownParts:
    empty = np.zeros((0, 3))
    return GrownParts(np.zeros((0, 1, 3)), np.zeros((0, 1, 3)), np.zeros((0, 1, 3)), empty, empty,
                      np.zeros(0, dtype=bool), margin, np.zeros(0, dtype=np.int64))


_STORES: "weakref.WeakKeyDictionary[Scenario, dict[float, _Store]]" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def grown_parts_near(scenario: Scenario, margin_m: float, lo: np.ndarray, hi: np.ndarray) -> GrownParts:
    """The scenario's parts grown by ``margin_m`` that meet any of the boxes [lo, hi] ((H, 3)
    each, metres); each part is grown once per scenario and margin."""
    with _LOCK:
        stores = _STORES.setdefault(scenario, {})
        store = stores.get(float(margin_m))
        if store is None:
            store = stores[float(margin_m)] = _Store(scenario, float(margin_m))
    return store.near(np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float)))
