"""Paired timing of the default solve between two checkouts of the project, on the same fresh maps.

    python -m studies.bench_compare OLD_CHECKOUT [NEW_CHECKOUT] [--seed 71] [--maps 20] [--relays 7,10]

A benchmark's median moves by 10-30 % from run to run on a small shared machine, more than a
change of a tenth in the solve's cost. Here each checkout (a folder holding ``arm2air_opt``;
NEW defaults to this one) gets a worker process that draws the same maps (``fresh_maps``, all
five families), loads the default start with one untimed solve, and then solves map after map
as this process asks: both workers solve map k before either solves map k + 1, the first of
them alternating, so that a slow spell of the machine falls on both alike. Each map is solved
once per checkout, from a fresh copy of the scenario (nothing cached on it). Prints each
checkout's CPU and wall median and p90 (the topology search's helper process is outside the
CPU time and inside the wall time) and the median over maps of the per-map CPU ratio
NEW / OLD, with the bottleneck ratio's range (the same chains give 1).

Runtime: about 1 min for the default 40 maps on two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from ._runs import parse_counts

# Run in the checkout (cwd, and first on PYTHONPATH: see _env), so that it imports that copy.
_WORKER = r"""
import copy, json, sys, time
import arm2air_opt as ao
from studies._fresh import fresh_maps
seed, maps_per = int(sys.argv[1]), int(sys.argv[2])
maps = [s for r in json.loads(sys.argv[3]) for s in fresh_maps(maps_per, seed * 1000 + r, relays=r)]
ao.solve(copy.deepcopy(maps[0]), time_limit=30)
print(json.dumps({"ready": ao.__file__, "maps": len(maps),
                  "names": [f"{s.provenance.family} {s.provenance.seed} N={s.relays}" for s in maps]}), flush=True)
for line in sys.stdin:
    scn = copy.deepcopy(maps[int(line)])
    c0, t0 = time.process_time(), time.perf_counter()
    res = ao.solve(scn, time_limit=30, rng=0)
    print(json.dumps([time.process_time() - c0, time.perf_counter() - t0, res.metrics.c_bot_bps]), flush=True)
"""


def _env(root: Path) -> dict:
    """The worker's environment: its checkout first on the path, for the solver helper processes
    it starts too (an older checkout's helper finds its package only so)."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH")) if p)}


def _checkout(path: str, flag: str) -> Path:
    root = Path(path).resolve()
    if not (root / "arm2air_opt" / "__init__.py").is_file() or not (root / "studies" / "_fresh.py").is_file():
        raise SystemExit(f"error: {flag}: {path!r} is not a checkout of the project (no arm2air_opt/ and studies/)")
    return root


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_compare", description=__doc__.split("\n\n")[0])
    p.add_argument("old", help="the checkout to compare against")
    p.add_argument("new", nargs="?", default=str(Path(__file__).resolve().parents[1]))
    p.add_argument("--seed", type=int, default=71)
    p.add_argument("--maps", type=int, default=20, help="maps per relay count")
    p.add_argument("--relays", default="7,10")
    p.add_argument("--per-map", action="store_true", help="one line per map whose bottleneck differs by over 0.1 %%")
    args = p.parse_args(argv)
    if args.maps < 1:
        raise SystemExit(f"error: --maps: {args.maps} must be at least 1")
    relays = parse_counts(args.relays, "--relays", least=1)
    roots = [_checkout(args.old, "old"), _checkout(args.new, "new")]
    workers = [subprocess.Popen([sys.executable, "-c", _WORKER, str(args.seed), str(args.maps),
                                 json.dumps(relays)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                cwd=root, env=_env(root)) for root in roots]
    try:
        counts, names = [], []
        for root, w in zip(roots, workers):
            line = w.stdout.readline()
            if not line:
                raise SystemExit(f"error: the worker for {root} ended before it was ready (its error is above)")
            ready = json.loads(line)
            if not Path(ready["ready"]).resolve().is_relative_to(root):
                raise SystemExit(f"error: the worker for {root} imported {ready['ready']}, another copy")
            counts.append(ready["maps"])
            names = ready["names"]
        times: list[list[tuple[float, float, float]]] = [[], []]
        for k in range(counts[0]):
            for i in ((0, 1) if k % 2 == 0 else (1, 0)):
                workers[i].stdin.write(f"{k}\n")
                workers[i].stdin.flush()
                line = workers[i].stdout.readline()
                if not line:
                    raise SystemExit(f"error: the worker for {roots[i]} ended at map {k} (its error is above)")
                times[i].append(tuple(json.loads(line)))
            print(f"map {k + 1}/{counts[0]}", end="\r", file=sys.stderr, flush=True)
    finally:
        for w in workers:
            if w.stdin:
                w.stdin.close()
            w.wait(timeout=60)
    old, new = (np.array(t) for t in times)
    print(f"seed {args.seed}, relays {relays}, {len(old)} maps")
    for name, root, a in (("old", roots[0], old), ("new", roots[1], new)):
        print(f"{name} {root}: CPU median {np.median(a[:, 0]):.3f} s, p90 {np.percentile(a[:, 0], 90):.3f} s; "
              f"wall median {np.median(a[:, 1]):.3f} s, p90 {np.percentile(a[:, 1], 90):.3f} s")
    ratio = new[:, 0] / old[:, 0]
    capacity = new[:, 2] / np.maximum(old[:, 2], 1e-300)
    if args.per_map:
        for k in np.flatnonzero(np.abs(capacity - 1.0) > 1e-3):
            print(f"  {names[k]}: bottleneck new / old {capacity[k]:.5f}, CPU {old[k, 0]:.3f} -> {new[k, 0]:.3f} s")
    print(f"new / old CPU per map: median {np.median(ratio):.3f} (quartiles {np.percentile(ratio, 25):.3f}, "
          f"{np.percentile(ratio, 75):.3f}); bottleneck new / old: {capacity.min():.5f} to {capacity.max():.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
