"""Benchmark of the grid-search baselines: implementations, and the six methods on the test maps.

    python -m studies.bench_grid_search [--quick] [--configs 1:0.5,20:2.0,20:1.0] [--cap 60]
    python -m studies.bench_grid_search --maps [--time-limit 60]

Implementations (default): one search from the gateway to the target of planning-test map
``highclutter 30000`` drawn at scale s (``scale_h = scale_v = s``: s times the 30 m base map,
so the horizontal layout is the same at every scale), on the 3D voxel grid and on its 2D twin
(the footprints at ``planar_altitude``, end points moved onto that plane so that they join it
at any pitch). Each configuration ``s:pitch`` fixes the cell size in metres, so the cell
count grows with s; 0.5 m at 1x is the grid that map is certified on. Compared, all on the
same graph (cells, moves, joins) and the same heuristic:

- ``numba``: ``baselines.grid_search`` (the module's kernel, compiled), exact expansion counts;
- ``python``: the same kernel run as plain Python (what an install without numba runs);
- ``heapq``: a plain-Python A*/Dijkstra with ``heapq`` and lazy deletion, exact counts;
- ``scipy``: ``scipy.sparse.csgraph.dijkstra`` from the start over the whole graph (no goal
  stop, no expansion count) and with ``limit`` = the shortest cost (a goal-bounded run);
  its graph construction is timed apart (``setup``);
- ``rustworkx``: ``dijkstra_search`` with a visitor that counts ``discover_vertex`` (exact)
  and stops at the goal, and ``astar_shortest_path`` with Python callables (its ``goal_fn``
  calls count pops, stale ones included: not an exact count).

``search s`` excludes the grid's construction and the end points' joins (``setup s``: the
joins, and for scipy and rustworkx the graph). Plain-Python and graph-library runs stop at
``--cap`` seconds, and are skipped on 3D grids above ``--max-graph-cells`` (their edge lists
would not fit in memory beside other work); rustworkx also above ``--max-rx-edges``. Wall
clock, this machine, one thread.

``--maps``: each of the six methods (``astar-3d`` ... ``dstar-2d``) through ``ao.solve`` with
``time_limit`` on the 9 planning-test maps and the first 10 comm-holdout maps: median
runtime, feasible count, median bottleneck (Mbit/s; an infeasible chain counts 0), median
expanded states and median search time.
"""

from __future__ import annotations

import argparse
import heapq
import math
import os
import platform
import statistics
import sys
import time
from importlib import metadata

import numpy as np

import arm2air_opt as ao
import baselines

from ._runs import format_table

METHODS = ("astar-3d", "dijkstra-3d", "dstar-3d", "astar-2d", "dijkstra-2d", "dstar-2d")
_BENCH_MAP = ("highclutter", 30_000)


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "absent"


# ----------------------------------------------------------------------------------------
# The reference implementations, on the graph of ``baselines.grid_search``


def _joins(grid: ao.FreeGrid, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cells = np.sort(grid.visible_cells(point))
    return cells, np.linalg.norm(grid.centres(cells) - point, axis=1)


def _heuristic(grid: ao.FreeGrid, goal: np.ndarray, g_cells: np.ndarray, g_costs: np.ndarray):
    """The kernel's A* heuristic as a Python function of a cell index."""
    slack = float(np.max(baselines.octile_distance(grid, grid.centres(g_cells) - goal) - g_costs))
    sx, sy, sz = (float(s) for s in grid.step)
    _, ny, nz = grid.shape
    xs, ys, zs = grid.xs.tolist(), grid.ys.tolist(), grid.zs.tolist()
    planar = grid.planar
    d2 = math.hypot(sx, sy)

    def h(v: int) -> float:
        i, r = divmod(v, ny * nz)
        j, k = divmod(r, nz)
        pairs = sorted(((abs(xs[i] - goal[0]) / sx, sx), (abs(ys[j] - goal[1]) / sy, sy))
                       + ((() if planar else ((abs(zs[k] - goal[2]) / sz, sz),))), reverse=True)
        if planar:
            (u1, s1), (u2, _) = pairs
            val = u2 * d2 + (u1 - u2) * s1
        else:
            (u1, s1), (u2, s2), (u3, s3) = pairs
            val = u3 * math.sqrt(s1 * s1 + s2 * s2 + s3 * s3) + (u2 - u3) * math.hypot(s1, s2) + (u1 - u2) * s1
        return max(val - slack, 0.0)

    return h


def heapq_search(grid: ao.FreeGrid, start, goal, algorithm: str, cap_s: float) -> dict:
    """A* or Dijkstra in plain Python: ``heapq`` with lazy deletion, closed set, stop at the
    goal's pop (the same graph, heuristic and tie-break as the kernel)."""
    s_cells, s_costs = _joins(grid, start)
    g_cells, g_costs = _joins(grid, goal)
    h = _heuristic(grid, goal, g_cells, g_costs) if algorithm == "astar" else (lambda v: 0.0)
    n = grid.n_cells
    nx, ny, nz = grid.shape
    src, sink = n, n + 1
    free = grid.free.ravel().tolist()
    goal_join = dict(zip(g_cells.tolist(), g_costs.tolist()))
    moves = [(int(o[0]), int(o[1]), int(o[2]), float(np.linalg.norm(o * grid.step))) for o in grid.offsets]
    t0 = time.perf_counter()
    g = [math.inf] * (n + 2)
    closed = bytearray(n + 2)
    g[src] = 0.0
    h0 = float(np.linalg.norm(goal - start)) if algorithm == "astar" else 0.0
    heap = [(h0, h0, src)]
    expanded = 0
    while heap:
        _, _, u = heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = 1
        expanded += 1
        if u == sink:
            break
        if expanded % 4096 == 0 and time.perf_counter() - t0 > cap_s:
            return {"expanded": expanded, "search_s": time.perf_counter() - t0, "cost_m": math.nan,
                    "note": f"stopped at the {cap_s:g} s cap"}
        gu = g[u]
        if u == src:
            succ = zip(s_cells.tolist(), s_costs.tolist())
        else:
            i, r = divmod(u, ny * nz)
            j, k = divmod(r, nz)
            succ = []
            for di, dj, dk, c in moves:
                a, b, e = i + di, j + dj, k + dk
                if 0 <= a < nx and 0 <= b < ny and 0 <= e < nz:
                    v = (a * ny + b) * nz + e
                    if free[v]:
                        succ.append((v, c))
            if u in goal_join:
                succ.append((sink, goal_join[u]))
        for v, c in succ:
            if closed[v]:
                continue
            nd = gu + c
            if nd < g[v]:
                g[v] = nd
                hv = 0.0 if v == sink else h(v)
                heapq.heappush(heap, (nd + hv, hv, v))
    return {"expanded": expanded, "search_s": time.perf_counter() - t0, "cost_m": g[sink], "note": ""}


def _edge_list(grid: ao.FreeGrid, start, goal):
    n = grid.n_cells
    rows, cols, weights = grid.edges()
    for node, point in ((n, start), (n + 1, goal)):
        cells, dist = _joins(grid, point)
        rows = np.concatenate([rows, np.full(len(cells), node), cells])
        cols = np.concatenate([cols, cells, np.full(len(cells), node)])
        weights = np.concatenate([weights, dist, dist])
    return rows, cols, weights


def scipy_search(grid: ao.FreeGrid, start, goal, cost: float) -> list[dict]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    t0 = time.perf_counter()
    n = grid.n_cells
    rows, cols, weights = _edge_list(grid, start, goal)
    graph = coo_matrix((weights, (rows, cols)), shape=(n + 2, n + 2)).tocsr()
    del rows, cols, weights
    setup = time.perf_counter() - t0
    out = []
    for label, limit in (("whole graph", np.inf), ("limit = cost", cost * (1 + 1e-9))):
        t0 = time.perf_counter()
        dist = dijkstra(graph, indices=n, limit=limit)
        out.append({"search_s": time.perf_counter() - t0, "setup_s": setup, "cost_m": float(dist[n + 1]),
                    "expanded": None, "note": f"{label}; {int(np.isfinite(dist).sum())} nodes reached"})
    return out


def rustworkx_search(grid: ao.FreeGrid, start, goal, cap_s: float) -> list[dict]:
    import rustworkx as rx
    from rustworkx.visit import DijkstraVisitor, StopSearch

    t0 = time.perf_counter()
    n = grid.n_cells
    rows, cols, weights = _edge_list(grid, start, goal)
    keep = rows < cols  # one edge per pair: PyGraph is undirected
    graph = rx.PyGraph()
    graph.add_nodes_from(range(n + 2))
    graph.add_edges_from(list(zip(rows[keep].tolist(), cols[keep].tolist(), weights[keep].tolist())))
    setup = time.perf_counter() - t0
    sink = n + 1

    class Count(DijkstraVisitor):
        def __init__(self):
            self.expanded = 0
            self.cost = math.nan
            self.t0 = time.perf_counter()

        def discover_vertex(self, v, score):
            self.expanded += 1
            if v == sink:
                self.cost = score
                raise StopSearch
            if self.expanded % 4096 == 0 and time.perf_counter() - self.t0 > cap_s:
                raise StopSearch

    visitor = Count()
    rx.dijkstra_search(graph, [n], weight_fn=float, visitor=visitor)
    out = [{"algorithm": "dijkstra", "search_s": time.perf_counter() - visitor.t0, "setup_s": setup,
            "cost_m": visitor.cost, "expanded": visitor.expanded,
            "note": "dijkstra_search + visitor" + ("" if np.isfinite(visitor.cost) else f"; stopped at {cap_s:g} s")}]
    g_cells, g_costs = _joins(grid, goal)
    h = _heuristic(grid, goal, g_cells, g_costs)
    pops = [0]

    def is_goal(v):
        pops[0] += 1
        return v == sink

    t0 = time.perf_counter()
    path = rx.astar_shortest_path(graph, n, is_goal, float, lambda v: 0.0 if v >= n else h(v))
    nodes = list(path)
    cost = sum(graph.get_edge_data(a, b) for a, b in zip(nodes[:-1], nodes[1:]))
    out.append({"algorithm": "astar", "search_s": time.perf_counter() - t0, "setup_s": setup, "cost_m": cost,
                "expanded": pops[0], "note": "astar_shortest_path; goal_fn calls (stale pops included)"})
    return out


# ----------------------------------------------------------------------------------------
# The tables


def implementations(configs: list[tuple[float, float]], cap_s: float, max_graph_cells: int,
                    max_rx_edges: int) -> list[dict]:
    rows = []
    family, seed = _BENCH_MAP
    for scale, pitch in configs:
        scn = ao.generate_city(family, seed, scale_h=scale, scale_v=scale)
        altitude = baselines.planar_altitude(scn)
        for dim in ("3D", "2D"):
            grid = ao.FreeGrid(scn, pitch=pitch, altitude=altitude if dim == "2D" else None)
            start, goal = scn.gateway.copy(), scn.target.copy()
            if dim == "2D":
                start[2] = goal[2] = altitude
            base = dict(scale=f"{scale:g}x", pitch=pitch, dim=dim, cells=grid.n_cells)

            def add(impl, algorithm, **vals):
                row = {**base, "impl": impl, "algorithm": algorithm, "expanded": None, "search_s": math.nan,
                       "setup_s": math.nan, "cost_m": math.nan, "note": ""}
                row.update(vals)
                row["expanded"] = "-" if row["expanded"] is None else str(row["expanded"])
                rows.append(row)
                print(format_table([row], _IMPL_COLUMNS).splitlines()[-1], flush=True)

            cost, kernel = math.nan, "python"
            for algorithm in baselines.SEARCHES:
                res = baselines.grid_search(grid, start, goal, algorithm)
                cost, kernel = res.length_m, res.kernel
                add(kernel, algorithm, expanded=res.expanded, search_s=res.time_s - res.setup_s,
                    setup_s=res.setup_s, cost_m=res.length_m)
            small = dim == "2D" or grid.n_cells <= max_graph_cells
            if not small:
                add("others", "-", note=f"skipped: {grid.n_cells:,} cells > --max-graph-cells")
                continue
            if kernel == "numba":
                for algorithm in baselines.SEARCHES:
                    res = baselines.grid_search(grid, start, goal, algorithm, time_limit=cap_s, kernel="python")
                    add("python", algorithm, expanded=res.expanded, search_s=res.time_s - res.setup_s,
                        setup_s=res.setup_s, cost_m=res.length_m,
                        note="same kernel, not compiled" + ("; stopped at the cap" if res.timed_out else ""))
            for algorithm in ("astar", "dijkstra"):
                t0 = time.perf_counter()
                out = heapq_search(grid, start, goal, algorithm, cap_s)
                add("heapq", algorithm, setup_s=time.perf_counter() - t0 - out["search_s"], **out)
            for out in scipy_search(grid, start, goal, cost):
                add("scipy", "dijkstra", **out)
            n_edges = int(np.count_nonzero(grid.free)) * len(grid.offsets) // 2
            if n_edges > max_rx_edges:
                add("rustworkx", "-", note=f"skipped: up to {n_edges:,} edges as Python tuples > --max-rx-edges")
                continue
            try:
                for out in rustworkx_search(grid, start, goal, cap_s):
                    add("rustworkx", **out)
            except ImportError:
                add("rustworkx", "-", note="not installed")
    return rows


_IMPL_COLUMNS = [("scale", "scale", ""), ("pitch", "pitch m", ".2f"), ("dim", "dim", ""), ("cells", "cells", ",d"),
                 ("impl", "impl", ""), ("algorithm", "search", ""), ("expanded", "expanded", ""),
                 ("search_s", "search s", ".4f"), ("setup_s", "setup s", ".3f"), ("cost_m", "cost m", ".3f"),
                 ("note", "note", "")]


def maps_table(time_limit: float, methods=METHODS) -> list[dict]:
    scenarios = ([("planning-test", s) for s in ao.split_scenarios("planning-test")]
                 + [("comm-holdout", s) for s in ao.split_scenarios("comm-holdout")[:10]])
    rows = []
    for method in methods:
        for split in ("planning-test", "comm-holdout"):
            runs = []
            for name, scn in scenarios:
                if name != split:
                    continue
                res = ao.solve(scn, method=method, time_limit=time_limit, rng=0)
                feasible = res.metrics is not None and res.metrics.feasible
                runs.append(dict(total=res.timings_s["total"], feasible=feasible,
                                 cbot=res.metrics.c_bot_bps / 1e6 if feasible else 0.0,
                                 expanded=res.solver.method_stats.get("expanded_states", 0),
                                 search=res.solver.method_stats.get("search_time_s", math.nan), status=res.status.value))
            row = dict(method=method, split=split, maps=len(runs),
                       runtime=statistics.median(r["total"] for r in runs),
                       feasible=sum(r["feasible"] for r in runs),
                       cbot=statistics.median(r["cbot"] for r in runs),
                       expanded=statistics.median(r["expanded"] for r in runs),
                       search=statistics.median(r["search"] for r in runs),
                       statuses=",".join(sorted({r["status"] for r in runs})))
            rows.append(row)
            print(format_table([row], _MAP_COLUMNS).splitlines()[-1], flush=True)
    return rows


_MAP_COLUMNS = [("method", "method", ""), ("split", "split", ""), ("maps", "maps", "d"),
                ("runtime", "median runtime s", ".3f"), ("feasible", "feasible", "d"),
                ("cbot", "median C_bot Mbit/s", ".3f"), ("expanded", "median expanded", ",.0f"),
                ("search", "median search s", ".4f"), ("statuses", "statuses", "")]


def _configs(text: str) -> list[tuple[float, float]]:
    out = []
    for item in text.split(","):
        scale, pitch = item.split(":")
        out.append((float(scale), float(pitch)))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_grid_search", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="scales 1x and 5x only, 10 s caps")
    p.add_argument("--configs", default="1:0.5,20:2.0,20:1.0", help="scale:pitch pairs (pitch in m)")
    p.add_argument("--cap", type=float, default=60.0, help="time cap of the plain-Python and library runs, s")
    p.add_argument("--max-graph-cells", type=int, default=5_000_000,
                   help="3D grids above this run the module's kernel only")
    p.add_argument("--max-rx-edges", type=int, default=6_000_000,
                   help="rustworkx runs only below this many (estimated) edges: its graph is built from Python tuples")
    p.add_argument("--maps", action="store_true", help="the six methods on the test maps instead")
    p.add_argument("--time-limit", type=float, default=60.0, help="solve() time limit per map (--maps), s")
    args = p.parse_args(argv)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    print(f"host: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; python "
          f"{platform.python_version()}, numpy {np.__version__}, scipy {_version('scipy')}, numba "
          f"{_version('numba')}, rustworkx {_version('rustworkx')}")
    print("command: python -m studies.bench_grid_search " + " ".join(sys.argv[1:] if argv is None else argv))
    if args.maps:
        print(f"six grid methods, time_limit {args.time_limit:g} s, rng 0, default pitch (FreeGrid: max(d_safe, "
              f"side/160)); 9 planning-test + first 10 comm-holdout maps")
        print(format_table([], _MAP_COLUMNS))
        maps_table(args.time_limit)
        return 0
    configs = [(1.0, 0.5), (5.0, 1.0)] if args.quick else _configs(args.configs)
    cap = min(args.cap, 10.0) if args.quick else args.cap
    family, seed = _BENCH_MAP
    print(f"map {family} {seed}, scale_h = scale_v = s; configs {configs}; cap {cap:g} s")
    print(format_table([], _IMPL_COLUMNS))
    implementations(configs, cap, args.max_graph_cells, args.max_rx_edges)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
