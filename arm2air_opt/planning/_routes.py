"""What path planners share: a free-space grid, a validity checker, and the step that turns
a collision-free path into a relay chain.

- ``FreeGrid``: cell centres of the workspace inside the altitude corridor (or of one flight
  altitude, the 2D twin), free when they lie outside every building grown by the scenario's
  clearance plus half a cell diagonal, so that the straight move between two neighbouring
  free centres keeps the clearance: every grid path keeps line of sight. 26-connected in 3D, 8-connected in 2D, with
  edges, a scipy csgraph view and cell look-ups.
- ``PlannerValidity``: point and segment tests against the exact buildings (optionally grown
  by a clearance) and the relay bounds, for sampling planners.
- ``path_to_chain``: a path cut greedily into line-of-sight hops of at most r_max, spread
  over the N+1 hops of the chain; ``resample_path`` for chains by arc length.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix

from .._errors import InputError
from ..scene._geometry import LOS_TOL_M, part_footprint, segments_blocked
from ..scene._scenario import Scenario

__all__ = ["FreeGrid", "PlannerValidity", "grid_route_chain", "path_to_chain", "resample_path", "line_of_sight_hops",
           "spread_hops", "MAX_CELLS_PER_AXIS"]

MAX_CELLS_PER_AXIS = 160
_RANGE_SAFETY = 1.0 - 1e-3  # hops a hair shorter than r_max, so rounding never breaks range


class FreeGrid:
    """The free cells of ``scenario`` (see the module docstring).

    ``pitch``: horizontal cell size in metres (default: the larger of ``d_safe`` and the
    workspace's longer side over ``max_cells_per_axis``); the vertical pitch is the same,
    fitted to the altitude corridor. ``altitude``: a planar grid at that height where every
    building blocks at any height (its footprint), the 2D twin of the 3D map.

    Attributes: ``xs``, ``ys``, ``zs`` (cell centres per axis), ``free`` (bool, shape
    ``(len(xs), len(ys), len(zs))``), ``step`` (cell size per axis), ``margin`` (the growth
    of every building), ``offsets`` (the neighbour moves).
    """

    def __init__(self, scenario: Scenario, *, pitch: float | None = None,
                 max_cells_per_axis: int = MAX_CELLS_PER_AXIS, altitude: float | None = None):
        ws = scenario.workspace
        size = ws.size[:2]
        if pitch is None:
            pitch = max(scenario.d_safe, float(size.max()) / max_cells_per_axis, 1e-3)
        elif not (isinstance(pitch, (int, float)) and np.isfinite(pitch) and pitch > 0):
            raise InputError("pitch", pitch, "must be a positive number of metres")
        counts = np.maximum(np.ceil(size / pitch).astype(int), 1)
        n_z = 1 if altitude is not None else max(2, int(np.ceil((ws.z_max - ws.z_min) / pitch)) + 1)
        cells = int(np.prod(counts)) * n_z
        if cells > 50_000_000:
            raise InputError("pitch", pitch, f"gives {cells:,} cells; at most 50,000,000 fit in memory")
        self.scenario = scenario
        self.pitch_xy = size / counts
        self.xs = ws.min[0] + (np.arange(counts[0]) + 0.5) * self.pitch_xy[0]
        self.ys = ws.min[1] + (np.arange(counts[1]) + 0.5) * self.pitch_xy[1]
        if altitude is None:
            self.zs = np.linspace(ws.z_min, ws.z_max, n_z)
            pitch_z = self.zs[1] - self.zs[0]
        else:
            if not (ws.z_min - LOS_TOL_M <= altitude <= ws.z_max + LOS_TOL_M):
                raise InputError("altitude", altitude, f"must lie in the corridor [{ws.z_min:g}, {ws.z_max:g}] m")
            self.zs = np.array([float(altitude)])
            pitch_z = 0.0
        self.planar = altitude is not None
        self.half_diagonal = 0.5 * float(np.sqrt(self.pitch_xy @ self.pitch_xy + pitch_z**2))
        self.margin = self.half_diagonal + scenario.clearance_m
        self.step = np.array([self.pitch_xy[0], self.pitch_xy[1], pitch_z])
        self.offsets = np.array([(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1)
                                 for dz in ((0,) if self.planar else (-1, 0, 1)) if (dx, dy, dz) != (0, 0, 0)])
        self.free = self._free_mask()

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.free.shape

    @property
    def n_cells(self) -> int:
        return self.free.size

    def _free_mask(self) -> np.ndarray:
        free = np.ones((len(self.xs), len(self.ys), len(self.zs)), dtype=bool)
        obs = self.scenario.obstacles
        axes = (self.xs, self.ys, self.zs)
        parts = [p for b in self.scenario.buildings for p in b.parts]
        for k in range(obs.n_parts):
            lo = obs.aabb_min[k] - self.margin
            hi = obs.aabb_max[k] + self.margin
            if self.planar:
                lo[2], hi[2] = -np.inf, np.inf
            idx = [np.nonzero((ax >= lo[d]) & (ax <= hi[d]))[0] for d, ax in enumerate(axes)]
            if any(len(i) == 0 for i in idx):
                continue
            gx, gy, gz = np.meshgrid(self.xs[idx[0]], self.ys[idx[1]], self.zs[idx[2]], indexing="ij")
            if self.planar:
                inside = _in_grown_polygon(part_footprint(parts[k]), np.stack([gx, gy], axis=-1), self.margin)
            else:
                pts = np.stack([gx, gy, gz], axis=-1)
                inside = np.all(pts @ obs.a[k].T <= obs.b[k] + self.margin, axis=-1)
            sub = free[np.ix_(*idx)]
            free[np.ix_(*idx)] = sub & ~inside
        return free

    def centres(self, flat_index) -> np.ndarray:
        """(M, 3) cell centres of the flat cell indices."""
        i, j, k = np.unravel_index(np.asarray(flat_index), self.free.shape)
        return np.stack([self.xs[i], self.ys[j], self.zs[k]], axis=-1)

    def cell_of(self, points) -> np.ndarray:
        """(M,) flat index of the cell that holds each (M, 3) point (clamped to the grid)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        idx = [np.clip(np.searchsorted(ax, p, side="left"), 0, len(ax) - 1) for ax, p in zip((self.xs, self.ys, self.zs), pts.T)]
        for d, ax in enumerate((self.xs, self.ys, self.zs)):   # nearest of the two neighbours
            lower = np.clip(idx[d] - 1, 0, len(ax) - 1)
            idx[d] = np.where(np.abs(ax[lower] - pts[:, d]) < np.abs(ax[idx[d]] - pts[:, d]), lower, idx[d])
        return np.ravel_multi_index(tuple(idx), self.free.shape)

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, lengths) of every move between neighbouring free cells, both ways."""
        shape = self.free.shape
        index = np.arange(self.free.size).reshape(shape)
        rows, cols, weights = [], [], []
        for off in self.offsets:
            if tuple(off) < (0, 0, 0):
                continue
            src, dst = _shifted(off, shape)
            both = self.free[src] & self.free[dst]
            a, b = index[src][both], index[dst][both]
            w = float(np.linalg.norm(off * self.step))
            rows += [a, b]
            cols += [b, a]
            weights.append(np.full(2 * len(a), w))
        if not rows:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros(0)
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)

    def graph(self, extra_nodes: int = 0) -> csr_matrix:
        """The free-cell graph as a scipy csgraph (n_cells x n_cells, edge lengths in m; with
        ``extra_nodes`` more nodes, unjoined, after the cells). Written in CSR form directly,
        each row's moves in the order of their column: the matrix that ``edges`` through COO
        gives. The end points' joins are added as a small matrix, not concatenated to the edge
        list: the same routes, faster."""
        if isinstance(extra_nodes, bool) or not isinstance(extra_nodes, (int, np.integer)) or extra_nodes < 0:
            raise InputError("extra_nodes", extra_nodes, "must be an integer >= 0")
        shape = self.free.shape
        moves = self.offsets @ np.array([shape[1] * shape[2], shape[2], 1])
        order = np.argsort(moves)                                   # ascending columns in a row
        valid = np.zeros(shape + (len(order),), dtype=bool)
        for k, off in enumerate(self.offsets[order]):
            src, dst = _shifted(off, shape)
            valid[src + (k,)] = self.free[src] & self.free[dst]
        row, move = np.nonzero(valid.reshape(self.n_cells, len(order)))
        lengths = np.linalg.norm(self.offsets[order] * self.step, axis=1)
        n = self.n_cells + extra_nodes
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(row, minlength=n), out=indptr[1:])
        return csr_matrix((lengths[move], row + moves[order][move], indptr), shape=(n, n))

    def visible_cells(self, point) -> np.ndarray:
        """Free cells within two cell diagonals of ``point`` that it sees (flat indices):
        where a path from an off-grid point (gateway, target) may join the grid. Only the
        index box around the point is scanned, so the cost does not grow with the grid."""
        point = np.asarray(point, dtype=float)
        reach = 4.0 * self.half_diagonal
        box = [np.arange(np.searchsorted(ax, p - reach, side="left"), np.searchsorted(ax, p + reach, side="right"))
               for ax, p in zip((self.xs, self.ys, self.zs), point)]
        if any(len(i) == 0 for i in box):
            return np.zeros(0, dtype=np.int64)
        sub = np.ix_(*box)
        local = np.argwhere(self.free[sub])
        flat = np.ravel_multi_index(tuple(b[local[:, d]] for d, b in enumerate(box)), self.free.shape)
        centres = self.centres(flat)
        near = np.linalg.norm(centres - point, axis=1) <= reach
        candidates, pts = flat[near], centres[near]
        blocked, _ = segments_blocked(np.broadcast_to(point, pts.shape), pts, self.scenario.obstacles,
                                      LOS_TOL_M - self.scenario.clearance_m)
        keep = np.ones(len(candidates), dtype=bool)
        keep[blocked] = False
        return candidates[keep]

    def shortest_path(self, start, goal) -> np.ndarray | None:
        """Waypoints from ``start`` to ``goal`` (both included) through free cells (scipy
        Dijkstra), or None when the grid does not join them."""
        from scipy.sparse.csgraph import dijkstra

        n = self.n_cells
        rows, cols, weights = [], [], []
        for node, point in ((n, start), (n + 1, goal)):
            near = self.visible_cells(point)
            if len(near) == 0:
                return None
            dist = np.linalg.norm(self.centres(near) - point, axis=1)
            rows += [np.full(len(near), node), near]
            cols += [near, np.full(len(near), node)]
            weights += [dist, dist]
        joins = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n + 2, n + 2))
        graph = self.graph(extra_nodes=2) + joins.tocsr()
        dist, pred = dijkstra(graph, indices=n, return_predecessors=True)
        if not np.isfinite(dist[n + 1]):
            return None
        path = []
        node = pred[n + 1]
        while node != n:
            path.append(node)
            node = pred[node]
        return np.vstack([start, self.centres(np.array(path[::-1], dtype=np.int64)), goal])


def _shifted(offset, shape) -> tuple[tuple[slice, ...], tuple[slice, ...]]:
    """Index slices of the cells that have a neighbour ``offset`` away in a grid of ``shape``,
    and of those neighbours, in the same order."""
    src = tuple(slice(max(0, -o), n - max(0, o)) for o, n in zip(offset, shape))
    dst = tuple(slice(max(0, o), n - max(0, -o)) for o, n in zip(offset, shape))
    return src, dst


def _in_grown_polygon(poly: np.ndarray, pts: np.ndarray, grow: float) -> np.ndarray:
    """Which points lie in the convex counter-clockwise polygon with every edge moved out by
    ``grow`` (a superset of the polygon grown by a disc of that radius)."""
    edge = np.roll(poly, -1, axis=0) - poly
    length = np.linalg.norm(edge, axis=1)
    rel = pts[..., None, :] - poly
    cross = (edge[:, 0] * rel[..., 1] - edge[:, 1] * rel[..., 0]) / np.where(length > 0, length, 1.0)
    return np.all(cross >= -grow, axis=-1)


class PlannerValidity:
    """Validity tests for sampling planners, against the exact buildings grown by
    ``clearance_m`` (default: the scenario's clearance, the verifier's geometry) and the relay
    bounds (workspace box and altitude corridor)."""

    def __init__(self, scenario: Scenario, clearance_m: float | None = None):
        clearance_m = scenario.clearance_m if clearance_m is None else clearance_m
        if isinstance(clearance_m, bool) or not (isinstance(clearance_m, (int, float)) and np.isfinite(clearance_m)
                                                  and clearance_m >= 0):
            raise InputError("clearance_m", clearance_m, "must be a finite number >= 0")
        self.scenario = scenario
        self.clearance_m = float(clearance_m)
        ws = scenario.workspace
        self.lower = np.array([ws.min[0], ws.min[1], ws.z_min])
        self.upper = np.array([ws.max[0], ws.max[1], ws.z_max])

    def points_valid(self, points) -> np.ndarray:
        """(M,) bool: inside the relay bounds and outside every (grown) building."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        inside = np.all((pts >= self.lower - LOS_TOL_M) & (pts <= self.upper + LOS_TOL_M), axis=1)
        grow = self.clearance_m - LOS_TOL_M
        return inside & (self.scenario.obstacles.building_containing(pts, grow=grow) < 0)

    def point_valid(self, point) -> bool:
        return bool(self.points_valid(point)[0])

    def segments_free(self, starts, ends) -> np.ndarray:
        """(S,) bool: which segments no (grown) building blocks."""
        starts = np.asarray(starts, dtype=float).reshape(-1, 3)
        ends = np.asarray(ends, dtype=float).reshape(-1, 3)
        blocked, _ = segments_blocked(starts, ends, self.scenario.obstacles, tol=LOS_TOL_M - self.clearance_m)
        free = np.ones(len(starts), dtype=bool)
        free[blocked] = False
        return free

    def segment_free(self, a, b) -> bool:
        return bool(self.segments_free(a, b)[0])


def line_of_sight_hops(scenario: Scenario, waypoints: np.ndarray) -> np.ndarray | None:
    """Greedy: from each hop start, jump to the farthest later waypoint in range and in
    sight (keeping the scenario's clearance). Returns the hop points (a subset of the waypoints, ends kept) or None where a
    waypoint sees no later one within range."""
    waypoints = np.asarray(waypoints, dtype=float)
    reach = scenario.r_max * _RANGE_SAFETY
    hops = [0]
    last = len(waypoints) - 1
    while hops[-1] != last:
        i = hops[-1]
        later = np.arange(i + 1, last + 1)
        later = later[np.linalg.norm(waypoints[later] - waypoints[i], axis=1) <= reach]
        if len(later) == 0:
            return None
        blocked, _ = segments_blocked(np.broadcast_to(waypoints[i], (len(later), 3)), waypoints[later],
                                      scenario.obstacles, LOS_TOL_M - scenario.clearance_m)
        visible = np.delete(later, blocked)
        if len(visible) == 0:
            return None
        hops.append(int(visible.max()))
    return waypoints[hops]


def spread_hops(hop_points: np.ndarray, n_hops: int) -> np.ndarray:
    """Split the hops into exactly ``n_hops`` pieces, each new piece going to the hop whose
    pieces are longest (min-max piece length); points lie evenly on their hop."""
    lengths = np.linalg.norm(np.diff(hop_points, axis=0), axis=1)
    pieces = np.ones(len(lengths), dtype=int)
    for _ in range(n_hops - len(lengths)):
        pieces[np.argmax(lengths / pieces)] += 1
    chain = [hop_points[0]]
    for a, b, m in zip(hop_points[:-1], hop_points[1:], pieces):
        for s in np.arange(1, m + 1) / m:
            chain.append((1 - s) * a + s * b)
    return np.array(chain)


def path_to_chain(scenario: Scenario, waypoints) -> tuple[np.ndarray | None, str]:
    """A collision-free path (gateway first, target last) as an (N+2, 3) chain whose hops
    keep line of sight and range: ``(chain, "")``, or ``(None, reason)`` when the path cannot
    be cut into at most N+1 such hops."""
    waypoints = np.asarray(waypoints, dtype=float)
    if waypoints.ndim != 2 or waypoints.shape[1] != 3 or len(waypoints) < 2:
        raise InputError("waypoints", f"shape {waypoints.shape}", "must be an (M >= 2, 3) path")
    hops = line_of_sight_hops(scenario, waypoints)
    if hops is None:
        return None, "the path cannot be cut into line-of-sight hops within r_max"
    if len(hops) - 1 > scenario.n_hops:
        return None, f"the path needs {len(hops) - 1} line-of-sight hops, more than N+1 = {scenario.n_hops}"
    return spread_hops(hops, scenario.n_hops), ""


def grid_route_chain(scenario: Scenario) -> tuple[np.ndarray | None, str, dict]:
    """The shortest path of the default ``FreeGrid`` as a chain (``path_to_chain``):
    ``(chain, "", stats)`` or ``(None, reason, stats)``. The city generator's proof that a
    map admits a chain, and the coarse start of the refinement."""
    grid = FreeGrid(scenario)
    waypoints = grid.shortest_path(scenario.gateway, scenario.target)
    stats = {"grid_cells": int(grid.free.size), "free_cells": int(grid.free.sum())}
    if waypoints is None:
        return None, "no free grid path joins the gateway and the target", stats
    stats["path_points"] = len(waypoints)
    chain, why = path_to_chain(scenario, waypoints)
    return chain, ("" if chain is not None else "the grid path: " + why), stats


def resample_path(waypoints, n_points: int) -> np.ndarray:
    """``n_points`` points evenly spaced by arc length along the polyline (ends included)."""
    waypoints = np.asarray(waypoints, dtype=float)
    if not (isinstance(n_points, (int, np.integer)) and n_points >= 2):
        raise InputError("n_points", n_points, "must be an integer >= 2")
    seg = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return np.repeat(waypoints[:1], n_points, axis=0)
    targets = np.linspace(0.0, s[-1], n_points)
    return np.stack([np.interp(targets, s, waypoints[:, d]) for d in range(waypoints.shape[1])], axis=1)
