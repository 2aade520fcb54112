"""Throughput of ``solve`` called from several threads of one process.

    python -m studies.bench_threads [--maps 16] [--threads 1,2,4] [--method arm2air] [--seed 7]
                                    [--time-limit 30]

Draws ``--maps`` maps of all five families from seeds outside every split, solves them once
sequentially (after one untimed warm-up solve that loads the default start), then again from
a thread pool of each size (each time drawn anew, so that no corridors are cached), and prints
per pool size: the wall time, maps per second, the speed-up over the first pool size, the
median time of one solve, and whether every chain equals the sequential one. The study
runner's processes, not threads, are the way to use several cores for a study: this measures
what a threaded program (a service, a GUI) gets.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import statistics
import sys
import time

import numpy as np

import arm2air_opt as ao

from ._fresh import fresh_maps
from ._runs import parse_counts


def _timed_solve(scn: ao.Scenario, method: str, time_limit: float) -> tuple[ao.Result, float]:
    t0 = time.perf_counter()
    res = ao.solve(scn, method=method, time_limit=time_limit, rng=0)
    return res, time.perf_counter() - t0


def _same(a: ao.Result, b: ao.Result) -> bool:
    return a.status is b.status and (a.chain is None) == (b.chain is None) and (
        a.chain is None or np.array_equal(a.chain, b.chain))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_threads", description=__doc__.split("\n\n")[0])
    p.add_argument("--maps", type=int, default=16)
    p.add_argument("--threads", default="1,2,4", help="pool sizes, comma-separated")
    p.add_argument("--method", default="arm2air")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--time-limit", type=float, default=30.0)
    args = p.parse_args(argv)
    if args.maps < 1:
        raise SystemExit(f"error: --maps: {args.maps} must be at least 1")
    pools = parse_counts(args.threads, "--threads", least=1)
    if not pools:
        raise SystemExit("error: --threads: give at least one pool size")
    if args.method not in ao.methods():
        raise SystemExit(f"error: --method: {args.method!r} is not one of {list(ao.methods())}")
    maps = fresh_maps(args.maps, args.seed)
    ao.solve(maps[0], method=args.method, time_limit=args.time_limit)      # loads the default start
    reference = [_timed_solve(s, args.method, args.time_limit)[0] for s in maps]
    print(f"{args.method}, {len(maps)} maps (seed {args.seed}), time limit {args.time_limit:g} s")
    base = None
    for threads in pools:
        drawn = fresh_maps(args.maps, args.seed)    # the same maps, as new objects: no cached corridors
        t0 = time.perf_counter()
        with cf.ThreadPoolExecutor(threads) as pool:
            runs = list(pool.map(lambda s: _timed_solve(s, args.method, args.time_limit), drawn))
        wall = time.perf_counter() - t0
        base = wall if base is None else base      # the first pool size is the reference
        same = sum(_same(r, ref) for (r, _), ref in zip(runs, reference))
        statuses = sorted({r.status.value for r, _ in runs})
        print(f"threads {threads:2d}: wall {wall:7.2f} s  {len(maps) / wall:6.2f} maps/s  "
              f"speed-up x{base / wall:4.2f}  median solve {statistics.median(t for _, t in runs):.3f} s  "
              f"same chains as sequential {same}/{len(maps)}  statuses {statuses}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
