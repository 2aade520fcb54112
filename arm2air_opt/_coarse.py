"""A cheap constructive feasibility certificate: a coarse free-space grid path, cut into
line-of-sight hops of at most r_max, then spread over the N+1 hops of a relay chain.

It is what the city generator uses to prove that a map admits a chain, and a simple
heuristic chain for tables. It is not one of the baselines (those live in ``baselines``).
"""

from __future__ import annotations

import time
from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ._geometry import segments_blocked
from ._metrics import evaluate
from ._result import Result, Status
from ._scenario import Scenario

__all__ = ["coarse_chain"]

_MAX_CELLS_PER_AXIS = 160
_RANGE_SAFETY = 1.0 - 1e-3  # hops a hair shorter than r_max, so rounding never breaks range


def coarse_chain(scenario: Scenario) -> Result:
    """Method ``"coarse-grid"``: FEASIBLE with a verified chain, or INFEASIBLE with the reason."""
    t0 = time.perf_counter()
    grid = _FreeGrid(scenario)
    waypoints = grid.shortest_path(scenario.gateway, scenario.target)
    t_path = time.perf_counter()
    timings = {"grid_path": t_path - t0}
    if waypoints is None:
        return _infeasible(timings, "no free grid path joins the gateway and the target")
    hops = _line_of_sight_hops(scenario, waypoints)
    if hops is None:
        return _infeasible(timings, "the grid path cannot be cut into line-of-sight hops")
    if len(hops) - 1 > scenario.n_hops:
        return _infeasible(timings, f"the grid path needs {len(hops) - 1} hops, more than N+1={scenario.n_hops}")
    chain = _spread(hops, scenario.n_hops)
    metrics = evaluate(scenario, chain)
    timings["hops"] = time.perf_counter() - t_path
    timings["total"] = time.perf_counter() - t0
    stats = {"grid_cells": int(grid.free.size), "free_cells": int(grid.free.sum()), "path_points": len(waypoints)}
    if metrics.feasible:
        return Result("coarse-grid", Status.FEASIBLE, chain, metrics, timings, stats)
    return Result("coarse-grid", Status.INFEASIBLE, chain, metrics, timings, stats,
                  message="; ".join(metrics.violations(scenario)))


def _infeasible(timings: dict, message: str) -> Result:
    return Result("coarse-grid", Status.INFEASIBLE, None, None, timings, {}, message)


class _FreeGrid:
    """Cell centres inside the workspace and altitude corridor, free when they lie outside
    every obstacle grown by half a cell diagonal: then the straight move between two
    neighbouring free centres cannot touch an obstacle (each point of it is within half a
    diagonal of a free centre), so every grid path is collision free."""

    def __init__(self, scenario: Scenario):
        ws = scenario.workspace
        size = ws.size[:2]
        pitch = max(scenario.d_safe, float(size.max()) / _MAX_CELLS_PER_AXIS, 1e-3)
        counts = np.maximum(np.ceil(size / pitch).astype(int), 1)
        self.pitch_xy = size / counts
        self.xs = ws.min[0] + (np.arange(counts[0]) + 0.5) * self.pitch_xy[0]
        self.ys = ws.min[1] + (np.arange(counts[1]) + 0.5) * self.pitch_xy[1]
        n_z = max(2, int(np.ceil((ws.z_max - ws.z_min) / pitch)) + 1)
        self.zs = np.linspace(ws.z_min, ws.z_max, n_z)
        pitch_z = self.zs[1] - self.zs[0]
        self.margin = 0.5 * float(np.sqrt(self.pitch_xy @ self.pitch_xy + pitch_z**2))
        self.step = np.array([self.pitch_xy[0], self.pitch_xy[1], pitch_z])
        self.scenario = scenario
        self.free = self._free_mask()

    def _free_mask(self) -> np.ndarray:
        free = np.ones((len(self.xs), len(self.ys), len(self.zs)), dtype=bool)
        obs = self.scenario.obstacles
        axes = (self.xs, self.ys, self.zs)
        for k in range(obs.n_parts):
            lo = obs.aabb_min[k] - self.margin
            hi = obs.aabb_max[k] + self.margin
            idx = [np.nonzero((ax >= lo[d]) & (ax <= hi[d]))[0] for d, ax in enumerate(axes)]
            if any(len(i) == 0 for i in idx):
                continue
            gx, gy, gz = np.meshgrid(self.xs[idx[0]], self.ys[idx[1]], self.zs[idx[2]], indexing="ij")
            pts = np.stack([gx, gy, gz], axis=-1)
            inside = np.all(pts @ obs.a[k].T <= obs.b[k] + self.margin, axis=-1)
            sub = free[np.ix_(*idx)]
            free[np.ix_(*idx)] = sub & ~inside
        return free

    def centres(self, flat_index: np.ndarray) -> np.ndarray:
        i, j, k = np.unravel_index(flat_index, self.free.shape)
        return np.stack([self.xs[i], self.ys[j], self.zs[k]], axis=-1)

    def shortest_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray | None:
        """Waypoints from start to goal (both included) through free cells, or None."""
        n_cells = self.free.size
        rows, cols, weights = self._grid_edges()
        for node, point in ((n_cells, start), (n_cells + 1, goal)):
            near = self._visible_cells(point)
            if len(near) == 0:
                return None
            dist = np.linalg.norm(self.centres(near) - point, axis=1)
            rows = np.concatenate([rows, np.full(len(near), node), near])
            cols = np.concatenate([cols, near, np.full(len(near), node)])
            weights = np.concatenate([weights, dist, dist])
        graph = coo_matrix((weights, (rows, cols)), shape=(n_cells + 2, n_cells + 2)).tocsr()
        dist, pred = dijkstra(graph, indices=n_cells, return_predecessors=True)
        if not np.isfinite(dist[n_cells + 1]):
            return None
        path = []
        node = pred[n_cells + 1]
        while node != n_cells:
            path.append(node)
            node = pred[node]
        return np.vstack([start, self.centres(np.array(path[::-1], dtype=np.int64)), goal])

    def _grid_edges(self):
        shape = self.free.shape
        index = np.arange(self.free.size).reshape(shape)
        offsets = [(dx, dy, dz) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                   if (dx, dy, dz) > (0, 0, 0)]
        rows, cols, weights = [], [], []
        for off in offsets:
            src = tuple(slice(max(0, -o), s - max(0, o)) for o, s in zip(off, shape))
            dst = tuple(slice(max(0, o), s - max(0, -o)) for o, s in zip(off, shape))
            both = self.free[src] & self.free[dst]
            a, b = index[src][both], index[dst][both]
            w = float(np.linalg.norm(np.array(off) * self.step))
            rows += [a, b]
            cols += [b, a]
            weights.append(np.full(2 * len(a), w))
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)

    @cached_property
    def _free_cells(self) -> tuple[np.ndarray, np.ndarray]:
        flat = np.flatnonzero(self.free)
        return flat, self.centres(flat)

    def _visible_cells(self, point: np.ndarray) -> np.ndarray:
        """Free cells within two cell diagonals of ``point`` that it sees."""
        flat, centres = self._free_cells
        near = np.linalg.norm(centres - point, axis=1) <= 4.0 * self.margin
        candidates, pts = flat[near], centres[near]
        blocked, _ = segments_blocked(np.broadcast_to(point, pts.shape), pts, self.scenario.obstacles)
        keep = np.ones(len(candidates), dtype=bool)
        keep[blocked] = False
        return candidates[keep]


def _line_of_sight_hops(scenario: Scenario, waypoints: np.ndarray) -> np.ndarray | None:
    """Greedy: from each hop start, jump to the farthest waypoint in range and in sight."""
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
                                      scenario.obstacles)
        visible = np.delete(later, blocked)
        if len(visible) == 0:
            return None
        hops.append(int(visible.max()))
    return waypoints[hops]


def _spread(hop_points: np.ndarray, n_hops: int) -> np.ndarray:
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
