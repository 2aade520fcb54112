"""Benchmark of the RRT baselines (OMPL's RRT, RRT-Connect and RRT*, each path turned into N
relays and polished) on the 9 planning-test maps and the first 10 comm-holdout maps.

    python -m studies.bench_rrt [--quick] [--time-limit 60] [--seed 0] [--methods rrt,rrt-star]

Prints, per split and method: feasible count, median runtime (the whole solve: planning,
conversion, polish, verification; wall clock on this machine), median bottleneck capacity
(Mbit/s, an infeasible chain counting 0, as in the paper) and median planner path length.
``--quick``: 2 maps per split and a 10 s time limit. ``--simplify`` and ``--densify`` pass the
methods' options of those names (see ``baselines._rrt``).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics

import arm2air_opt as ao
import baselines

from ._runs import format_table, package_versions

_SPLITS = (("planning-test", 9), ("comm-holdout", 10))


def bench(split: str, scenarios: list[ao.Scenario], methods: list[str], time_limit: float, seed: int,
          method_options: dict) -> list[dict]:
    rows = []
    for method in methods:
        runtimes, caps, lengths, statuses = [], [], [], []
        for scn in scenarios:
            res = ao.solve(scn, method=method, time_limit=time_limit, rng=seed, method_options=method_options)
            runtimes.append(res.timings_s["total"])
            feasible = res.metrics is not None and res.metrics.feasible
            caps.append(res.metrics.c_bot_bps / 1e6 if feasible else 0.0)
            lengths.append(res.solver.method_stats.get("path_length_m", float("nan")))
            statuses.append(res.status.value)
        found = [x for x in lengths if x == x]
        rows.append({
            "split": split, "method": method, "maps": len(scenarios),
            "feasible": sum(c > 0 for c in caps),
            "runtime": statistics.median(runtimes),
            "c_bot": statistics.median(caps),
            "length": statistics.median(found) if found else float("nan"),
            "statuses": ", ".join(f"{s} {statuses.count(s)}" for s in sorted(set(statuses))),
        })
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_rrt", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="2 maps per split, 10 s time limit")
    p.add_argument("--time-limit", type=float, default=None, help="seconds per solve (default 60; 10 with --quick)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default=",".join(baselines.RRT_PLANNERS))
    p.add_argument("--simplify", action="store_true", help="OMPL's path simplifier on every path")
    p.add_argument("--densify", action="store_true", help="points along the path's edges before the hop cutting")
    args = p.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    for m in methods:
        if m not in baselines.RRT_PLANNERS:
            p.error(f"--methods: {m!r} is not one of {list(baselines.RRT_PLANNERS)}")
    time_limit = args.time_limit if args.time_limit is not None else (10.0 if args.quick else 60.0)
    options = {k: True for k in ("simplify", "densify") if getattr(args, k)}
    versions = package_versions()
    print(f"host: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"ompl {versions.get('ompl', '?')}; time limit {time_limit:g} s; seed {args.seed}; options {options}")
    rows = []
    for split, count in _SPLITS:
        scenarios = ao.split_scenarios(split)[: 2 if args.quick else count]
        rows += bench(split, scenarios, methods, time_limit, args.seed, options)
    print(format_table(rows, [("split", "split", ""), ("method", "method", ""), ("maps", "maps", ""),
                              ("feasible", "feasible", ""), ("runtime", "runtime s", ".3f"),
                              ("c_bot", "C_bot Mbit/s", ".3f"), ("length", "path m", ".1f"),
                              ("statuses", "statuses", "")]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
