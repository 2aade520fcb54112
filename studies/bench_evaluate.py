"""Benchmark of the exact verifier: time of ``evaluate`` for one chain and of
``evaluate_many`` for 10,000 chains, on a 100-building generated map and on Delft.

    python -m studies.bench_evaluate [--chains 10000] [--repeats 5]

Prints medians over the repeats (wall clock, this machine). Chains are the coarse
grid-path chain with Gaussian noise on the relays, so that both feasible and infeasible
chains, and blocked and free hops, are timed.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

import arm2air_opt as ao


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench(name: str, scn: ao.Scenario, n_chains: int, repeats: int, rng: np.random.Generator) -> None:
    base = ao.coarse_chain(scn)
    start = base.chain if base.chain is not None else ao.straight_chain(scn)
    chains = np.repeat(start[None], n_chains, axis=0)
    chains[:, 1:-1] += rng.normal(0.0, 0.05 * scn.r_max, size=chains[:, 1:-1].shape)
    parts = sum(len(b.parts) for b in scn.buildings)
    one = _median_time(lambda: ao.evaluate(scn, chains[0]), max(repeats, 50))
    many = _median_time(lambda: ao.evaluate_many(scn, chains), repeats)
    batch = ao.evaluate_many(scn, chains)
    print(f"{name}: {len(scn.buildings)} buildings ({parts} convex parts, "
          f"{scn.obstacles.a.shape[1]} faces max), N={scn.relays}")
    print(f"  evaluate, 1 chain          {one * 1e3:8.3f} ms  (median of {max(repeats, 50)})")
    print(f"  evaluate_many, {n_chains} chains {many:8.3f} s   (median of {repeats}; "
          f"{many / n_chains * 1e6:.1f} us per chain)")
    print(f"  feasible {int(batch.feasible.sum())}/{n_chains}, blocked hops "
          f"{int((~batch.hop_los).sum())}/{batch.hop_los.size}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_evaluate", description=__doc__.split("\n\n")[0])
    p.add_argument("--chains", type=int, default=10_000)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    print(f"host: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"numpy {np.__version__}")
    rng = np.random.default_rng(0)
    bench("highclutter seed 1, 100 buildings", ao.generate_city("highclutter", 1, n_buildings=100),
          args.chains, args.repeats, rng)
    bench("delft (CityJSON)", ao.import_cityjson(ao.shipped_city("delft")), args.chains, args.repeats, rng)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
