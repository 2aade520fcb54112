"""How the default solve scales: generated downtown cities grown with their area (30 to ~500
buildings, the relay count growing with them), and the relay count at the default size.

    python -m studies.bench_scale [--quick] [--seeds 2] [--time-limit 30] [--seed 0] [--no-real]

Each city is a fresh draw (seeds from ``FRESH_SEED_RANGE``) solved once by ``solve(scn,
time_limit=...)``, the default method. One line per city: buildings, relays, the free-space
decomposition that ran (``grid``: one exact grid; ``tiled``: the box decomposition tile by tile)
and its region count and measured coverage, the corridor build time, the solve's wall time and
its stages (``timings_s``, those of 50 ms or more), status (and the stage the time ran out in),
the bottleneck capacity, the longest hop over the straight-line bound, and the process's peak
resident memory so far (``ru_maxrss``: cities run smallest first, so a rise is the city's own).

Then the real cities (``studies._real_cities``): tiled copies of the shipped Delft model,
2,560 and 19,360 buildings (``--quick``: the first), import to solve, one child process each
(about 20 s and 1-2 min more).

Runtime (2 shared cores): ``--quick`` (one seed, 30 to 252 buildings, 7 and 15 relays) 40 s;
the default (two seeds of every setting) 4 min, most of it the cities of 170 to 500 buildings
reaching their 30 s time limit.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time

import arm2air_opt as ao
from arm2air_opt.corridors import free_space_corridors

from ._fresh import fresh_maps
from ._real_cities import real_city_lines

# (scale_h, buildings, relays): the area grows with scale_h^2, heights with scale_h / 1.5
GROWN = ((1.0, 30, 10), (1.5, 96, 14), (2.0, 170, 18), (2.5, 252, 21), (3.0, 496, 28))
RELAYS = (7, 10, 15, 20, 30)             # at the default downtown size
QUICK_GROWN = GROWN[:1] + GROWN[1:2] + GROWN[3:4]
QUICK_RELAYS = (7, 15)
_MIN_STAGE_S = 0.05


def _settings(quick: bool) -> list[tuple[str, dict]]:
    grown = QUICK_GROWN if quick else GROWN
    relays = QUICK_RELAYS if quick else RELAYS
    out = [(f"grown x{s:g}", dict(scale_h=s, scale_v=s / 1.5, n_buildings=n, relays=r)) for s, n, r in grown]
    return out + [(f"relays {r}", dict(relays=r)) for r in relays]


def _line(name: str, scn: ao.Scenario, time_limit: float) -> str:
    t = time.perf_counter()
    res = ao.solve(scn, time_limit=time_limit)
    wall = time.perf_counter() - t
    rec = res.solver
    corr = free_space_corridors(scn)          # the solve's own corridors (cached on the scenario)
    stages = " ".join(f"{k}={v:.2f}" for k, v in res.timings_s.items() if k != "total" and v >= _MIN_STAGE_S)
    status = res.status.value + (f" ({rec.ran_out_in})" if rec.ran_out_in else "")
    verified = res.chain is not None and ao.evaluate(scn, res.chain).feasible
    gap = rec.bounds.gap_to_straight_line_bound if rec.bounds is not None else None
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return (f"{name:12s} bld {len(scn.buildings):4d} N {scn.relays:3d}  {rec.corridor_decomposition or '-':5s} "
            f"regions {rec.regions or 0:5d} cov {rec.corridor_coverage or float('nan'):.3f} "
            f"corridors {corr.build_time_s:6.2f} s  solve {wall:6.2f} s  {status:28s} "
            f"verified {'yes' if verified else 'no ':3s} bottleneck {res.metrics.c_bot_bps / 1e6:8.2f} Mbps "
            f"gap_sl {'-' if gap is None else f'{gap:.3f}':6s} peak {peak_mb:6.0f} MB | {stages}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, fewer sizes and relay counts")
    ap.add_argument("--seeds", type=int, default=2, help="fresh draws per setting (default 2; --quick: 1)")
    ap.add_argument("--time-limit", type=float, default=30.0, help="seconds per solve (default 30)")
    ap.add_argument("--seed", type=int, default=0, help="draws the maps' seeds (default 0)")
    ap.add_argument("--no-real", action="store_true", help="leave out the real (tiled Delft) cities")
    args = ap.parse_args(argv)
    seeds = 1 if args.quick else args.seeds
    if seeds < 1:
        ap.error(f"--seeds must be at least 1 (got {seeds})")
    print(f"bench_scale: {seeds} fresh seed(s) per setting, time limit {args.time_limit:g} s", flush=True)
    for k, (name, generate) in enumerate(_settings(args.quick)):
        for scn in fresh_maps(seeds, args.seed + k, families=("downtown",), **generate):
            print(_line(name, scn, args.time_limit), flush=True)
    if not args.no_real:
        real_city_lines(args.time_limit, quick=args.quick)  # prints its lines as they come
    return 0


if __name__ == "__main__":
    sys.exit(main())
