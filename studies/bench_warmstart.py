"""Latency of the warm starts' ``propose(scenario)``: learned, aligned prior, coarse chain.

    python -m studies.bench_warmstart [--split comm-holdout] [--maps 30] [--threads 1]

Each start proposes once per map on fresh scenario objects (so no per-scenario memo
helps), after one untimed call that loads the checkpoint and warms the caches. Prints the
median, 90th percentile and maximum per start in milliseconds.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import arm2air_opt as ao


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_warmstart", description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=sorted(ao.SPLITS), default="comm-holdout")
    p.add_argument("--maps", type=int, default=30)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default %(default)s)")
    args = p.parse_args(argv)

    import torch

    import arm2air_learn as al

    torch.set_num_threads(args.threads)
    specs = ao.split_specs(args.split)[: args.maps]
    starts = {"learned": al.default_learned_start(), "aligned-prior": al.default_aligned_start(),
              "coarse-grid": ao.CoarseChainStart()}
    warm = ao.generate_city(*specs[0], split=args.split)
    for start in starts.values():
        start.propose(warm)
    print(f"{len(specs)} maps of {args.split}, torch threads {args.threads}")
    print(f"{'start':>14}  {'median ms':>9}  {'p90 ms':>7}  {'max ms':>7}")
    for name, start in starts.items():
        times = []
        for family, seed in specs:
            scn = ao.generate_city(family, seed, split=args.split)
            t0 = time.perf_counter()
            relays = start.propose(scn)
            times.append(1e3 * (time.perf_counter() - t0))
            if relays.shape != (scn.relays, 3):
                raise SystemExit(f"error: {name} proposed shape {relays.shape}")
        print(f"{name:>14}  {statistics.median(times):9.2f}  {np.percentile(times, 90):7.2f}  {max(times):7.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
