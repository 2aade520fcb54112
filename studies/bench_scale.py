"""How the default solve scales: generated downtown cities grown with their area (30 to ~500
buildings, the relay count growing with them), and the relay count at the default size.

    python -m studies.bench_scale [--quick] [--seeds 2] [--time-limit 30] [--seed 0]
                                  [--settings "grown x2.5,relays 15"] [--rows rows.jsonl] [--no-real]

Each city is a fresh draw (seeds from ``FRESH_SEED_RANGE``) solved once by ``solve(scn,
time_limit=...)``, the default method, in one process with the learned start loaded (one untimed
warm-up solve first). One line per city: buildings, relays, the free-space decomposition that
ran (``grid``: one exact grid; ``tiled``: the box decomposition tile by tile) and its region
count and measured coverage, the corridor build time, the solve's wall and CPU time (this
process's ``time.process_time``: the topology search's MILP runs in a helper process and is in
the wall time only, as ``mi``), its stages (``timings_s``, those of 50 ms or more), status (and
the stage the time ran out in), the bottleneck capacity, the longest hop over the straight-line
bound, and the process's peak resident memory so far (``ru_maxrss``: cities run smallest first,
so a rise is the city's own). Then one line per setting: the median and largest wall and CPU
times, the statuses, the topology searches, and the median region count; and the targets' ratio,
the median time at 15 relays over that at 7. ``--rows`` appends every city's figures as JSON
lines, so that two versions of the code can be compared map by map.

Then the real cities (``studies._real_cities``): tiled copies of the shipped Delft model,
2,560 and 19,360 buildings (``--quick``: the first), import to solve, one child process each
(about 20 s and 1-2 min more; left out with ``--no-real`` or ``--settings``).

Runtime (2 shared cores): five seeds of ``grown x2.5,grown x3,relays 7,relays 15`` about
1.5 min (before issue 25's solver side, 11 min: every grown city reached its 30 s limit).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import statistics
import sys
import time
from pathlib import Path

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


def _row(name: str, scn: ao.Scenario, time_limit: float) -> dict:
    t, cpu = time.perf_counter(), time.process_time()
    res = ao.solve(scn, time_limit=time_limit)
    wall, cpu = time.perf_counter() - t, time.process_time() - cpu
    rec = res.solver
    gap = rec.bounds.gap_to_straight_line_bound if rec.bounds is not None else None
    return dict(setting=name, seed=scn.provenance.seed, buildings=len(scn.buildings), relays=scn.relays,
                decomposition=rec.corridor_decomposition, regions=rec.regions or 0,
                coverage=rec.corridor_coverage, corridors_s=free_space_corridors(scn).build_time_s,
                wall_s=wall, cpu_s=cpu, status=res.status.value, ran_out_in=rec.ran_out_in,
                verified=bool(res.chain is not None and ao.evaluate(scn, res.chain).feasible),
                c_bot_bps=float(res.metrics.c_bot_bps), gap_sl=gap, topology=bool(rec.topology_search),
                nlp_iterations=rec.nlp_iterations, winner=rec.winner, searches=len(rec.mi or []),
                search_s=sum(m.get("time_s") or 0.0 for m in rec.mi or []),
                peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                stages={k: round(v, 4) for k, v in res.timings_s.items() if k != "total"})


def _line(r: dict) -> str:
    stages = " ".join(f"{k}={v:.2f}" for k, v in r["stages"].items() if v >= _MIN_STAGE_S)
    status = r["status"] + (f" ({r['ran_out_in']})" if r["ran_out_in"] else "")
    gap = "-" if r["gap_sl"] is None else f"{r['gap_sl']:.3f}"
    return (f"{r['setting']:12s} bld {r['buildings']:4d} N {r['relays']:3d}  {r['decomposition'] or '-':5s} "
            f"regions {r['regions']:5d} cov {r['coverage'] or float('nan'):.3f} "
            f"corridors {r['corridors_s']:6.2f} s  solve {r['wall_s']:6.2f} s (cpu {r['cpu_s']:6.2f})  "
            f"{status:28s} verified {'yes' if r['verified'] else 'no ':3s} "
            f"bottleneck {r['c_bot_bps'] / 1e6:8.2f} Mbps gap_sl {gap:6s} peak {r['peak_mb']:6.0f} MB | {stages}")


def _summary(name: str, rows: list[dict]) -> str:
    wall, cpu = [r["wall_s"] for r in rows], [r["cpu_s"] for r in rows]
    statuses = dict(collections.Counter(r["status"] for r in rows))
    return (f"{name:12s} maps {len(rows):3d}  median {statistics.median(wall):6.2f} s (cpu "
            f"{statistics.median(cpu):6.2f})  max {max(wall):6.2f} s (cpu {max(cpu):6.2f})  "
            f"regions {statistics.median(r['regions'] for r in rows):6.0f}  "
            f"topology {sum(r['topology'] for r in rows)}  verified {sum(r['verified'] for r in rows)}  {statuses}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one seed, fewer sizes and relay counts")
    ap.add_argument("--seeds", type=int, default=2, help="fresh draws per setting (default 2; --quick: 1)")
    ap.add_argument("--time-limit", type=float, default=30.0, help="seconds per solve (default 30)")
    ap.add_argument("--seed", type=int, default=0, help="draws the maps' seeds (default 0)")
    ap.add_argument("--settings", default="", help="only these settings, comma-separated (e.g. 'grown x2.5,relays 15')")
    ap.add_argument("--rows", type=Path, default=None, help="append every city's figures to this JSON-lines file")
    ap.add_argument("--no-real", action="store_true", help="leave out the real (tiled Delft) cities")
    args = ap.parse_args(argv)
    seeds = 1 if args.quick else args.seeds
    if seeds < 1:
        ap.error(f"--seeds must be at least 1 (got {seeds})")
    settings = list(enumerate(_settings(args.quick)))
    if args.settings:
        wanted = [s.strip() for s in args.settings.split(",") if s.strip()]
        unknown = sorted(set(wanted) - {name for _, (name, _) in settings})
        if unknown:
            ap.error(f"--settings: {unknown} not among {[name for _, (name, _) in settings]}")
        settings = [(k, s) for k, s in settings if s[0] in wanted]
    print(f"bench_scale: {seeds} fresh seed(s) per setting, seed {args.seed}, time limit {args.time_limit:g} s, "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    ao.solve(ao.generate_city("downtown", 7), time_limit=args.time_limit)     # loads the learned start
    by_setting: dict[str, list[dict]] = {}
    for k, (name, generate) in settings:
        for scn in fresh_maps(seeds, args.seed + k, families=("downtown",), **generate):
            row = _row(name, scn, args.time_limit)
            by_setting.setdefault(name, []).append(row)
            print(_line(row), flush=True)
            if args.rows is not None:
                args.rows.parent.mkdir(parents=True, exist_ok=True)
                with args.rows.open("a") as f:
                    f.write(json.dumps(row) + "\n")
    print(f"per setting (load average {os.getloadavg()[0]:.1f}):")
    for name, rows in by_setting.items():
        print(_summary(name, rows))
    if "relays 7" in by_setting and "relays 15" in by_setting:
        m7, m15 = (statistics.median(r["wall_s"] for r in by_setting[f"relays {n}"]) for n in (7, 15))
        c7, c15 = (statistics.median(r["cpu_s"] for r in by_setting[f"relays {n}"]) for n in (7, 15))
        print(f"median at 15 relays over 7: wall x{m15 / m7:.2f}, cpu x{c15 / c7:.2f}")
    if not args.no_real and not args.settings:
        real_city_lines(args.time_limit, quick=args.quick)  # prints its lines as they come
    return 0


if __name__ == "__main__":
    sys.exit(main())
