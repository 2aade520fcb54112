"""Cost of three-dimensional search: paired 2D and 3D grid searches as the map grows.

    python -m studies.search_cost [--quick] [--scales 1,2,5,10,20] [--maps 9] [--out runs/search_cost]
                                  [--pitch-base 0.5] [--pitch-exponent 0.5] [--repeats 5]
                                  [--time-limit 60] [--workers K] [--executor inline|local|ray]

The maps are the planning-test specs (``ao.split_specs("planning-test")``: nine
``highclutter`` seeds) drawn at ``scale_h = scale_v = s`` for s in 1x, 2x, 5x, 10x, 20x. A
layout depends on (family, seed) only, so the maps of one seed share their horizontal
geometry exactly at every scale. On each map A*, Dijkstra and D* Lite
(``baselines.grid_search``) search from the gateway to the target on the 3D voxel grid of the
altitude corridor (``ao.FreeGrid(scn, pitch=p)``, 26-connected) and on its 2D twin, the
building footprints at ``baselines.planar_altitude(scn)`` with both end points moved onto
that plane (``ao.FreeGrid(scn, pitch=p, altitude=...)``, 8-connected). Each (map, scale,
dimension, algorithm) is one task of the study runner; the grid is built in the worker.

Pitch rule: ``p = 0.5 m x s ** 0.5`` (``--pitch-base``, ``--pitch-exponent``). 0.5 m is the
grid every 1x map is connected on; a fixed 0.5 m would outgrow what a ``FreeGrid`` holds at
20x, and a pitch that scales with the map (exponent 1, the methods' default ``d_safe``) gives
the same grid at every scale, so the cost would not grow at all. Under the square-root rule
the cells per layer grow as s and the layers of the corridor as sqrt(s) (``summary.csv``
gives the cell counts and whether every search found a path).

Time is the search's own wall time (``GridSearchResult.time_s``: the end points' joins, the
search and the path extraction; not the grid's construction, reported as ``grid_s``), the
best of ``--repeats`` runs in one worker (one thread), as ``timeit`` takes it: on shared
cores a millisecond search is often preempted for a few ms, which the minimum leaves out and
a median of few runs does not. Expanded states are exact and the same in every repeat.
Arm2Air's time at each scale is ``ao.solve(scn, method="arm2air")`` on the 3D map (its
r_max and d_safe scale with ``scale_h``), timed as every solve task of the runner (free-space
corridors prebuilt, worker warmed up). It is the whole pipeline to a verified chain of seven
relays from the default start (the learned transformer where ``arm2air_learn`` is
installed), not a search alone, and its problem does not grow with the map: every length of
the map scales together, and nothing in it is a grid of fixed cell size. The certified
corridor optimum (``micp``, SCIP) of each 1x map gives the map statistics
(``studies._mapstats``).

Writes ``results.csv`` (one row per task), ``summary.csv`` / ``summary.md`` (medians per scale,
dimension and algorithm; the 3D/2D ratios beside the paper's at 20x; Arm2Air per scale; map
statistics), ``search_cost.png`` (the paper's Fig. 2: median time and expanded states against
scale, log axes), ``representative.png`` (Arm2Air's and the optimum's chains on 1x maps) and
``run.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import logging
import math
import statistics
import time
from pathlib import Path

import numpy as np

import arm2air_opt as ao
import baselines

from ._mapstats import PAPER_IMPLIED, map_statistics
from ._runs import (Task, add_runner_arguments, format_table, parse_numbers, run_tasks, runner_options, write_csv,
                    write_run_info)
from ._tasks import refine_options_to_dict

__all__ = ["FIELDS", "PAPER_RATIOS_20X", "SCALES", "main", "pitch_m", "search_task"]

SCALES = (1.0, 2.0, 5.0, 10.0, 20.0)
SPLIT = "planning-test"
LABELS = {"astar": "A*", "dijkstra": "Dijkstra", "dstar": "D* Lite"}
# The paper at 20x (Sec. "Cost of Three-Dimensional Search"): "3D planning took 34.8 times
# longer for A*, 79.9 times longer for D*, and 116.5 times longer for Dijkstra ... Explored
# states increased by factors of 10.2, 10.4, and 37.8" (read in the same order).
PAPER_RATIOS_20X = {"astar": (34.8, 10.2), "dstar": (79.9, 10.4), "dijkstra": (116.5, 37.8)}
FIELDS = ["map", "family", "seed", "scale", "dim", "method", "status", "found", "pitch_m", "cells", "free_cells",
          "grid_shape", "expanded", "time_s", "setup_s", "grid_s", "length_m", "feasible", "c_bot_mbps", "message"]


def pitch_m(scale: float, base: float = 0.5, exponent: float = 0.5) -> float:
    """The grid pitch of a map drawn at ``scale``: ``base x scale ** exponent`` metres."""
    for name, value in (("scale", scale), ("base", base)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ao.InputError(name, value, "must be a positive number")
    if not (isinstance(exponent, (int, float)) and 0.0 <= exponent <= 1.0):
        raise ao.InputError("exponent", exponent, "must lie in [0, 1]")
    return float(base) * float(scale) ** float(exponent)


def search_task(task: dict) -> dict:
    """One grid search of a task dictionary: options ``scale``, ``pitch``, ``dim`` ("2d" or
    "3d"), ``algorithm``, ``repeats``, ``search_limit`` (s per run); data ``family``, ``seed``.
    The map and its grid are built here, in the worker."""
    opts, data = task["options"], task["data"]
    scale, dim, algorithm = float(opts["scale"]), opts["dim"], opts["algorithm"]
    if dim not in ("2d", "3d"):
        raise ao.InputError("dim", dim, "must be '2d' or '3d'")
    scn = ao.generate_city(data["family"], int(data["seed"]), scale_h=scale, scale_v=scale)
    altitude = baselines.planar_altitude(scn) if dim == "2d" else None
    t0 = time.perf_counter()
    grid = ao.FreeGrid(scn, pitch=float(opts["pitch"]), altitude=altitude)
    grid_s = time.perf_counter() - t0
    start, goal = scn.gateway.copy(), scn.target.copy()
    if altitude is not None:
        start[2] = goal[2] = altitude
    runs = [baselines.grid_search(grid, start, goal, algorithm, time_limit=float(opts.get("search_limit", 120.0)))
            for _ in range(max(1, int(opts.get("repeats", 1))))]
    res = runs[-1]
    if len({r.expanded for r in runs if not r.timed_out}) > 1:
        raise RuntimeError(f"expanded states differ between repeats: {[r.expanded for r in runs]}")
    status = "found" if res.found else ("timeout" if res.timed_out else "no-path")
    return {"status": status, "found": bool(res.found), "expanded": int(res.expanded),
            "time_s": min(r.time_s for r in runs), "times_s": [r.time_s for r in runs],
            "setup_s": min(r.setup_s for r in runs), "grid_s": grid_s,
            "length_m": float(res.length_m) if res.found else None, "cells": int(grid.n_cells),
            "free_cells": int(np.count_nonzero(grid.free)), "grid_shape": list(grid.free.shape),
            "kernel": res.kernel, "message": res.reason}


def _map_name(family: str, seed: int, scale: float) -> str:
    return f"{family}-{seed}@{scale:g}x"


def _tasks(specs, scales, args) -> list[Task]:
    budget = max(120.0, 4 * args.time_limit)
    tasks = []
    for family, seed in specs:
        for s in scales:
            for dim in ("3d", "2d"):
                for algorithm in baselines.SEARCHES:
                    opts = {"scale": s, "pitch": pitch_m(s, args.pitch_base, args.pitch_exponent), "dim": dim,
                            "algorithm": algorithm, "repeats": args.repeats, "search_limit": args.time_limit}
                    tasks.append(Task("search_cost", _map_name(family, seed, s), f"{algorithm}-{dim}",
                                      "studies.search_cost:search_task", options=opts,
                                      data={"family": family, "seed": seed}, budget_s=budget))
    refine = refine_options_to_dict()
    for family, seed in specs:
        for s in scales:
            scn = ao.generate_city(family, seed, scale_h=s, scale_v=s)
            base = {"time_limit": args.time_limit, "refine": refine, "prebuild": True, "warm_up": True}
            data = {"scenario": ao.scenario_to_dict(scn)}
            tasks.append(Task("search_cost", _map_name(family, seed, s), "arm2air", "studies._tasks:solve_task",
                              options=base | {"method": "arm2air"}, data=data, budget_s=budget))
            if s == 1.0:
                tasks.append(Task("search_cost", _map_name(family, seed, s), "micp", "studies._tasks:solve_task",
                                  options=base | {"method": "micp", "backend": "scip"}, data=data, budget_s=budget))
    return tasks


def _flat(rows: list[dict], pitches: dict[float, float]) -> list[dict]:
    flat = []
    for r in rows:
        out = r["out"] or {}
        name, _, scale = r["map"].partition("@")
        family, _, seed = name.rpartition("-")
        row = {"map": name, "family": family, "seed": int(seed), "scale": float(scale.rstrip("x")),
               "method": r["method"], "status": r["status"], "message": (out.get("message") or r["error"] or "")[:200]}
        if r["method"] in ("arm2air", "micp"):
            row |= {"dim": "3d", "found": bool(out.get("feasible")), "feasible": bool(out.get("feasible")),
                    "time_s": out.get("time_s"), "c_bot_mbps": out.get("c_bot_mbps"), "length_m": out.get("length_m")}
        else:
            algorithm, _, dim = r["method"].rpartition("-")
            row |= {"dim": dim, "method": algorithm, "found": bool(out.get("found")), "expanded": out.get("expanded"),
                    "pitch_m": pitches.get(row["scale"]),
                    "time_s": out.get("time_s"), "setup_s": out.get("setup_s"), "grid_s": out.get("grid_s"),
                    "length_m": out.get("length_m"), "cells": out.get("cells"), "free_cells": out.get("free_cells"),
                    "grid_shape": "x".join(str(v) for v in out.get("grid_shape") or [])}
        flat.append(row)
    return flat


def _median(values) -> float:
    values = [float(v) for v in values if v is not None]
    return statistics.median(values) if values else math.nan


def _search_summary(flat: list[dict], pitches: dict[float, float]) -> list[dict]:
    out = []
    for s in sorted({f["scale"] for f in flat}):
        for dim in ("3d", "2d"):
            for algorithm in baselines.SEARCHES:
                mine = [f for f in flat if f["scale"] == s and f["dim"] == dim and f["method"] == algorithm]
                if not mine:
                    continue
                ok = [f for f in mine if f["found"]]
                out.append({"scale": s, "dim": dim.upper(), "algorithm": LABELS[algorithm], "key": algorithm,
                            "pitch_m": pitches.get(s, math.nan), "cells": _median(f["cells"] for f in mine),
                            "found": f"{len(ok)}/{len(mine)}", "time_s": _median(f["time_s"] for f in ok),
                            "expanded": _median(f["expanded"] for f in ok)})
    return out


def _ratios(flat: list[dict], summary: list[dict]) -> list[dict]:
    """3D/2D per scale and algorithm: the ratio of the medians (what the figure shows) and
    the median of the per-map ratios (paired)."""
    med = {(s["scale"], s["dim"], s["key"]): s for s in summary}
    by_map = {(f["map"], f["scale"], f["dim"], f["method"]): f for f in flat if f["found"]}
    out = []
    for s in sorted({f["scale"] for f in flat}):
        for algorithm in baselines.SEARCHES:
            three, two = med.get((s, "3D", algorithm)), med.get((s, "2D", algorithm))
            if three is None or two is None:
                continue
            paired = {k: [] for k in ("time_s", "expanded")}
            for (name, sc, dim, m), f in by_map.items():
                twin = by_map.get((name, sc, "2d", m))
                if sc == s and dim == "3d" and m == algorithm and twin is not None:
                    for k in paired:
                        paired[k].append(f[k] / twin[k])
            paper = PAPER_RATIOS_20X[algorithm] if s == 20.0 else (math.nan, math.nan)
            out.append({"scale": s, "algorithm": LABELS[algorithm],
                        "time_ratio": three["time_s"] / two["time_s"], "time_ratio_paired": _median(paired["time_s"]),
                        "paper_time_ratio": paper[0],
                        "expanded_ratio": three["expanded"] / two["expanded"],
                        "expanded_ratio_paired": _median(paired["expanded"]), "paper_expanded_ratio": paper[1]})
    return out


def _arm2air_summary(flat: list[dict], summary: list[dict]) -> list[dict]:
    out = []
    for s in sorted({f["scale"] for f in flat}):
        mine = [f for f in flat if f["scale"] == s and f["method"] == "arm2air"]
        if not mine:
            continue
        astar = next((x for x in summary if x["scale"] == s and x["dim"] == "3D" and x["key"] == "astar"), None)
        out.append({"scale": s, "maps": len(mine), "feasible": f"{sum(f['feasible'] for f in mine)}/{len(mine)}",
                    "time_s": _median(f["time_s"] for f in mine),
                    "c_bot_mbps": _median(f["c_bot_mbps"] if f["feasible"] else 0.0 for f in mine),
                    "astar3d_time_s": math.nan if astar is None else astar["time_s"]})
    return out


def _map_stats(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        if r["method"] != "micp" or not r["map"].endswith("@1x"):
            continue
        res = ((r["out"] or {}).get("result"))
        certified = ao.Result.from_dict(res) if res else None
        scn = ao.generate_city(*_spec(r["map"]), scale_h=1.0, scale_v=1.0)
        out.append({"map": r["map"].partition("@")[0]} | map_statistics(scn, certified))
    return out


def _spec(name: str) -> tuple[str, int]:
    family, _, seed = name.partition("@")[0].rpartition("-")
    return family, int(seed)


_SEARCH_COLUMNS = [("scale", "scale", "g"), ("dim", "dim", ""), ("algorithm", "search", ""),
                   ("pitch_m", "pitch m", ".3f"),
                   ("cells", "cells", ",.0f"), ("found", "found", ""), ("time_s", "median time s", ".5f"),
                   ("expanded", "median expanded", ",.0f")]
_RATIO_COLUMNS = [("scale", "scale", "g"), ("algorithm", "search", ""), ("time_ratio", "time 3D/2D", ".1f"),
                  ("time_ratio_paired", "paired", ".1f"), ("paper_time_ratio", "paper", ".1f"),
                  ("expanded_ratio", "expanded 3D/2D", ".1f"), ("expanded_ratio_paired", "paired", ".1f"),
                  ("paper_expanded_ratio", "paper", ".1f")]
_ARM_COLUMNS = [("scale", "scale", "g"), ("maps", "maps", "d"), ("feasible", "feasible", ""),
                ("time_s", "Arm2Air median time s", ".3f"), ("c_bot_mbps", "median C_bot Mbit/s", ".3f"),
                ("astar3d_time_s", "A* 3D median search s", ".5f")]
_STAT_COLUMNS = [("map", "map (1x)", ""), ("gt_distance_m", "|t-g| m", ".2f"), ("blocked_length_m", "blocked m", ".2f"),
                 ("c_up_mbps", "C_up Mbit/s", ".3f"), ("opt_d_max_m", "opt D_max m", ".3f"),
                 ("opt_c_bot_mbps", "opt C_bot Mbit/s", ".3f"), ("detour_ratio", "detour", ".3f")]


def _fill(rows: list[dict], columns) -> list[dict]:
    return [{f: (math.nan if r.get(f) is None else r[f]) for f, _, _ in columns} for r in rows]


def _markdown(rows: list[dict], columns) -> str:
    def cell(v, spec):
        if isinstance(v, float) and math.isnan(v):
            return ""
        return format(v, spec) if spec else str(v)

    lines = ["| " + " | ".join(h for _, h, _ in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r[f], s) for f, _, s in columns) + " |" for r in rows]
    return "\n".join(lines)


def _plot(flat: list[dict], path: Path) -> None:
    rows = [{"method": LABELS.get(f["method"], "Arm2Air"), "scale": f["scale"], "dim": f["dim"],
             "time_s": f["time_s"], "expanded": f.get("expanded")}
            for f in flat if f["found"] and f["method"] != "micp"]
    fig = ao.plot_search_cost(rows, None)
    fig.suptitle("Paired 2D/3D grid search (planning-test layouts), Arm2Air on the 3D maps", fontsize=9)
    fig.savefig(path, dpi=130)


def _plot_chains(rows: list[dict], path: Path, n_maps: int = 3) -> bool:
    chains: dict[str, dict[str, list]] = {}
    for r in rows:
        if r["method"] in ("arm2air", "micp") and r["map"].endswith("@1x"):
            res = (r["out"] or {}).get("result")
            chains.setdefault(r["map"], {})[r["method"]] = None if not res else res.get("chain")
    names = [m for m in chains if all(chains[m].get(k) is not None for k in ("arm2air", "micp"))][:n_maps]
    if not names:
        return False
    scns = [ao.generate_city(*_spec(m), scale_h=1.0, scale_v=1.0) for m in names]
    ao.plot_representative(scns, {"Arm2Air": [np.asarray(chains[m]["arm2air"]) for m in names],
                                  "certified optimum (micp)": [np.asarray(chains[m]["micp"]) for m in names]}, path)
    return True


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.search_cost", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="2 maps at 1x and 5x, one run per search")
    p.add_argument("--scales", default=",".join(f"{s:g}" for s in SCALES), help="comma-separated map scales")
    p.add_argument("--maps", type=int, default=9, help="first K planning-test specs (default %(default)s)")
    p.add_argument("--pitch-base", type=float, default=0.5, help="pitch at 1x, m (default %(default)s)")
    p.add_argument("--pitch-exponent", type=float, default=0.5,
                   help="pitch = base x scale ** exponent (default %(default)s)")
    p.add_argument("--repeats", type=int, default=5, help="runs per search; the best time is kept")
    p.add_argument("--time-limit", type=float, default=60.0,
                   help="seconds per Arm2Air / micp solve and per search run (default %(default)s)")
    p.add_argument("--out", type=Path, default=Path("runs/search_cost"))
    add_runner_arguments(p)
    args = p.parse_args(argv)
    scales = parse_numbers(args.scales, "--scales")
    if args.quick:
        scales, args.maps, args.repeats = [1.0, 5.0], 2, 1
    if not scales or any(not s > 0 for s in scales):
        raise SystemExit(f"error: --scales: {args.scales!r} must hold positive numbers")
    if not 1 <= args.maps <= len(ao.split_specs(SPLIT)):
        raise SystemExit(f"error: --maps: {args.maps} must lie in [1, {len(ao.split_specs(SPLIT))}]")
    if args.repeats < 1 or not args.time_limit > 0:
        raise SystemExit("error: --repeats must be at least 1 and --time-limit positive")
    try:
        pitches = {s: pitch_m(s, args.pitch_base, args.pitch_exponent) for s in scales}
    except ao.InputError as exc:
        raise SystemExit(f"error: {exc}") from None
    logging.getLogger("drake").setLevel(logging.WARNING)
    specs = ao.split_specs(SPLIT)[: args.maps]
    write_run_info(args.out, "search_cost", {
        "split": SPLIT, "specs": specs, "scales": scales, "pitch_rule": f"{args.pitch_base:g} m x s ** "
        f"{args.pitch_exponent:g}", "pitches_m": pitches, "repeats": args.repeats, "time_limit_s": args.time_limit,
        "numba": importlib.util.find_spec("numba") is not None})
    t0 = time.perf_counter()
    rows = run_tasks(_tasks(specs, scales, args), args.out, **runner_options(args))
    flat = _flat(rows, pitches)
    write_csv(args.out / "results.csv", flat, FIELDS)

    summary = _search_summary(flat, pitches)
    ratios = _ratios(flat, summary)
    arm = _arm2air_summary(flat, summary)
    stats = _map_stats(rows)
    if stats:
        stats.append({"map": "median"} | {k: _median(s.get(k) for s in stats) for k, _, _ in _STAT_COLUMNS[1:]})
    tables = [("Median search cost per scale (median over maps of each search's best of %d runs; "
               "pitch = %g m x s^%g)" % (args.repeats, args.pitch_base, args.pitch_exponent),
               _fill(summary, _SEARCH_COLUMNS), _SEARCH_COLUMNS),
              ("3D/2D ratios (ratio of medians; median of per-map ratios); paper at 20x", ratios, _RATIO_COLUMNS),
              ("Arm2Air on the 3D maps", arm, _ARM_COLUMNS),
              ("Map statistics at 1x (certified optimum: micp, scip); paper-implied at 3x: chain %.3f m, "
               "C_bot %.3f Mbit/s" % (PAPER_IMPLIED["chain_length_m"], PAPER_IMPLIED["c_bot_mbps"]),
               _fill(stats, _STAT_COLUMNS), _STAT_COLUMNS)]
    md = []
    for title, table, columns in tables:
        print(f"\n{title}\n{format_table(table, columns)}")
        md.append(f"### {title}\n\n{_markdown(table, columns)}\n")
    (args.out / "summary.md").write_text("\n".join(md), encoding="utf-8")
    write_csv(args.out / "summary.csv", [{"table": "search"} | r for r in summary]
              + [{"table": "ratio"} | r for r in ratios] + [{"table": "arm2air"} | r for r in arm],
              ["table", "scale", "dim", "algorithm", "pitch_m", "cells", "found", "time_s", "expanded",
               "time_ratio", "time_ratio_paired", "paper_time_ratio", "expanded_ratio", "expanded_ratio_paired",
               "paper_expanded_ratio", "maps", "feasible", "c_bot_mbps", "astar3d_time_s"])
    write_csv(args.out / "mapstats.csv", stats, [k for k, _, _ in _STAT_COLUMNS])
    _plot(flat, args.out / "search_cost.png")
    figures = "search_cost.png" + (", representative.png" if _plot_chains(rows, args.out / "representative.png")
                                   else "")
    print(f"\n{len(rows)} tasks in {time.perf_counter() - t0:.1f} s; wrote {args.out}/results.csv, summary.csv, "
          f"summary.md, mapstats.csv, {figures}, run.json (rows in rows.jsonl)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
