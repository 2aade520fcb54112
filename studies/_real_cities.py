"""The real-city rows of the scale benchmark: grids of translated copies of the shipped Delft
model (160 buildings each, ``tile_cityjson``), as a user meets such a tile: a CityJSONSeq
stream imported, its scenario saved compact (``.npz``) and loaded, then ``solve(scn,
time_limit=...)``.

Each city runs in a fresh child process, so that its peak resident memory (``ru_maxrss``) is
its own. One line per city: buildings, wall and CPU seconds (``time.process_time``: the
machine may be shared) of the import, the compact save and load (and the readable JSON's
load, for comparison), the solve's wall time, its stages (``timings_s``), the decomposition
that ran, status, the bottleneck, and the peak memory. The files are written to a temporary
folder and removed.

    python -m studies._real_cities [--grids 4x4,11x11] [--time-limit 30]
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import sys
import tempfile
import time
import warnings
from pathlib import Path

GRIDS = ((4, 4), (11, 11))  # 2,560 and 19,360 buildings
QUICK_GRIDS = ((4, 4),)
_MIN_STAGE_S = 0.05


def real_city_lines(time_limit: float, quick: bool = False, grids=None) -> list[str]:
    """The benchmark's lines, one per tiled city (``grids``: (nx, ny) pairs)."""
    grids = grids or (QUICK_GRIDS if quick else GRIDS)
    ctx = multiprocessing.get_context("spawn")
    out = []
    for grid in grids:
        with ctx.Pool(1) as pool:
            out.append(pool.apply(_city_line, (tuple(grid), float(time_limit))))
        print(out[-1], flush=True)
    return out


def _timed(fn, *args):
    t, c = time.perf_counter(), time.process_time()
    value = fn(*args)
    return value, time.perf_counter() - t, time.process_time() - c


def _city_line(grid: tuple[int, int], time_limit: float) -> str:
    import arm2air_opt as ao

    with tempfile.TemporaryDirectory() as tmp:
        stream = ao.tile_cityjson(ao.shipped_city("delft"), Path(tmp) / "delft.city.jsonl", nx=grid[0], ny=grid[1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ao.CityJSONWarning)  # Delft's flat parts, reported once per copy
            scn, imp_s, imp_cpu = _timed(ao.import_cityjson, stream)
        _, save_s, _ = _timed(ao.save_scenario, scn, Path(tmp) / "s.npz")
        ao.save_scenario(scn, Path(tmp) / "s.json")
        loaded, load_s, load_cpu = _timed(ao.load_scenario, Path(tmp) / "s.npz")
        _, json_s, json_cpu = _timed(ao.load_scenario, Path(tmp) / "s.json")
    _, startup_s, _ = _timed(ao.default_warm_start)  # its first load (imports) is start-up, as in the CLI
    res, solve_s, solve_cpu = _timed(lambda: ao.solve(loaded, time_limit=time_limit))
    rec = res.solver
    stages = " ".join(f"{k}={v:.2f}" for k, v in res.timings_s.items() if k != "total" and v >= _MIN_STAGE_S)
    status = res.status.value + (f" ({rec.ran_out_in})" if rec.ran_out_in else "")
    c_bot = res.metrics.c_bot_bps / 1e6 if res.metrics is not None else 0.0
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return (f"delft {grid[0]}x{grid[1]:<3d} bld {len(scn.buildings):6d} N {scn.relays:2d}  "
            f"import {imp_s:6.2f} s (cpu {imp_cpu:6.2f})  save npz {save_s:5.2f} s  "
            f"load npz {load_s:5.2f} s (cpu {load_cpu:5.2f}) json {json_s:5.2f} s (cpu {json_cpu:5.2f})  "
            f"start-up {startup_s:5.2f} s  solve {solve_s:6.2f} s (cpu {solve_cpu:6.2f})  "
            f"import+load+solve {imp_s + load_s + solve_s:6.2f} s  "
            f"{rec.corridor_decomposition or '-':5s} {status:28s} bottleneck {c_bot:7.2f} Mbps  "
            f"peak {peak_mb:6.0f} MB | {stages}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", default=",".join(f"{x}x{y}" for x, y in GRIDS), help="e.g. 4x4,11x11")
    ap.add_argument("--time-limit", type=float, default=30.0, help="seconds per solve (default 30)")
    args = ap.parse_args(argv)
    try:
        grids = [tuple(int(n) for n in g.split("x")) for g in args.grids.split(",")]
    except ValueError:
        grids = []
    if not grids or any(len(g) != 2 or min(g) < 1 for g in grids):
        ap.error(f"--grids must look like 4x4,11x11 (got {args.grids!r})")
    real_city_lines(args.time_limit, grids=grids)
    return 0


if __name__ == "__main__":
    sys.exit(main())
