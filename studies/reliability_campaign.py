"""Reliability campaign: many solves over families, scales, relay counts and real cities,
each in its own process, judged by an independent checker.

    python -m studies.reliability_campaign [--quick] [--methods arm2air,micp] [--time-limit 10]
                                           [--seeds 2] [--out runs/reliability]

Generated maps: every family at scales 1, 3 and 6 with 3, 7 and 12 relays, one map per seed
(``--seeds``: how many seeds, 101, 202, ...); the shipped cities with 5 and 7 relays. Rows are
keyed by map, method and time limit, so runs at another ``--time-limit`` add to the same store.

For every solve it records how the process ended (a crash is a signal or an abort code), the
Result's status, whether a chain claimed feasible passes an independent check, and the
deadline overrun (the solve's own total time minus its limit). The independent check does
not use the project's verifier: it samples every hop every 2 cm against each building part
grown by the clearance (half-spaces, point by point), and checks range, separation,
altitude and workspace directly from the coordinates. It prints a table and writes
``results.jsonl`` (one row per solve, resumable) and ``summary.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import arm2air_opt as ao

FAMILIES = ("uniform", "grid", "downtown", "highclutter")
CITIES = ("delft", "rotterdam", "denhaag")
_SAMPLE_STEP_M = 0.02
_TOL_M = 1e-6


def independent_check(scn: ao.Scenario, chain: np.ndarray) -> list[str]:
    """Violations of the hard constraints found without the project's verifier."""
    found = []
    x = np.asarray(chain, dtype=float)
    if not (np.allclose(x[0], scn.gateway) and np.allclose(x[-1], scn.target)):
        found.append("endpoints")
    hops = np.linalg.norm(np.diff(x, axis=0), axis=1)
    if np.any(hops > scn.r_max + _TOL_M):
        found.append(f"range: {hops.max():.6f} > {scn.r_max}")
    rates = scn.channel.capacity_bps(hops)
    if np.any(rates < scn.channel.min_rate_bps * (1 - 1e-6)):
        found.append("rate")
    n = len(x)
    for i, j in itertools.combinations(range(n), 2):
        if (i, j) != (0, n - 1) and np.linalg.norm(x[i] - x[j]) < scn.d_safe - _TOL_M:
            found.append(f"separation {i}-{j}")
    ws = scn.workspace
    relays = x[1:-1]
    if np.any(relays[:, 2] < ws.z_min - _TOL_M) or np.any(relays[:, 2] > ws.z_max + _TOL_M):
        found.append("altitude")
    if np.any(relays < ws.min - _TOL_M) or np.any(relays > ws.max + _TOL_M):
        found.append("workspace")
    parts = [(p.halfspaces, i) for i, b in enumerate(scn.buildings) for p in b.parts]
    for h, (a, b) in enumerate(zip(x[:-1], x[1:])):
        s = np.linspace(0.0, 1.0, max(2, int(np.ceil(np.linalg.norm(b - a) / _SAMPLE_STEP_M)) + 1))
        pts = a[None] + s[:, None] * (b - a)[None]
        for (A, bb), i in parts:
            # inside the part grown by the clearance by more than 0.1 mm (the sampling resolution
            # allows no finer test; the corridors keep a 1 mm pad beyond the clearance)
            if np.any(np.all(pts @ A.T < bb + scn.clearance_m - 1e-4, axis=1)):
                found.append(f"hop {h} inside building {i}")
                break
    return found


def _maps(quick: bool, n_seeds: int = 2):
    scales = (1.0, 3.0) if quick else (1.0, 3.0, 6.0)
    relays = (5,) if quick else (3, 7, 12)
    seeds = (101,) if quick else tuple(101 * (k + 1) for k in range(n_seeds))
    for family, scale, n, seed in itertools.product(FAMILIES, scales, relays, seeds):
        yield f"{family}-s{scale:g}-n{n}-{seed}", dict(family=family, seed=seed, relays=n, scale_h=scale,
                                                        scale_v=max(1.0, 2.0 * scale / 3.0))
    for city in (CITIES[:1] if quick else CITIES):
        for n in ((7,) if quick else (5, 7)):
            yield f"{city}-n{n}", dict(city=city, relays=n)


def _scenario(spec: dict) -> ao.Scenario:
    if "city" in spec:
        return ao.import_cityjson(ao.shipped_city(spec["city"]), relays=spec["relays"])
    return ao.generate_city(spec["family"], spec["seed"], relays=spec["relays"], scale_h=spec["scale_h"],
                            scale_v=spec["scale_v"])


def _solve_in_child(path: Path, out: Path, method: str, time_limit: float) -> tuple[int, float, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "arm2air_opt", "solve", str(path), "--out", str(out), "--method", method,
           "--time-limit", str(time_limit)]
    t = time.perf_counter()
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=time_limit * 4 + 120)
        return done.returncode, time.perf_counter() - t, (done.stderr or "")[-400:]
    except subprocess.TimeoutExpired:
        return -9, time.perf_counter() - t, "hung: killed by the campaign"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.reliability_campaign", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="a few maps (CI)")
    p.add_argument("--methods", default="arm2air,micp")
    p.add_argument("--time-limit", type=float, default=10.0)
    p.add_argument("--seeds", type=int, default=2, help="seeds per generated map kind (not with --quick)")
    p.add_argument("--out", type=Path, default=Path("runs/reliability"))
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error(f"--seeds: {args.seeds} must be at least 1")
    methods = [m for m in args.methods.split(",") if m]
    args.out.mkdir(parents=True, exist_ok=True)
    store = args.out / "results.jsonl"
    done = {}
    if store.exists():
        for line in store.read_text().splitlines():
            try:
                row = json.loads(line)
                done[(row["map"], row["method"], row["time_limit"])] = row
            except (json.JSONDecodeError, KeyError):
                continue                   # a torn last line: the solve is redone
    rows = list(done.values())
    for name, spec in _maps(args.quick, args.seeds):
        if any(m == name and method == "-" for m, method, _ in done):
            continue                       # not drawn: at no time limit
        try:
            scn = _scenario(spec)
        except ao.InputError as exc:       # a map that cannot be drawn is a row too
            row = {"map": name, "method": "-", "time_limit": args.time_limit, "outcome": "no map",
                   "message": str(exc)}
            rows.append(row)
            with store.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"{name:28s} no map: {exc}", flush=True)
            continue
        path = args.out / "maps" / f"{name}.json"
        path.parent.mkdir(exist_ok=True)
        ao.save_scenario(scn, path)
        for method in methods:
            key = (name, method, args.time_limit)
            if key in done:
                continue
            out = args.out / "results" / f"{name}-{method}.json"
            out.parent.mkdir(exist_ok=True)
            out.unlink(missing_ok=True)
            code, wall, err = _solve_in_child(path, out, method, args.time_limit)
            row = {"map": name, "method": method, "time_limit": args.time_limit, "exit": code, "wall_s": wall,
                   "buildings": len(scn.buildings), "relays": scn.relays}
            if code < 0 or code in (134, 139) or not out.exists():
                row.update(outcome="crash" if code != -9 else "hang", message=err.strip().splitlines()[-1:] or "")
            else:
                res = ao.Result.load(out)
                row.update(outcome="result", status=res.status.value, solve_s=res.timings_s.get("total"),
                           overrun_s=res.timings_s.get("total", 0.0) - args.time_limit, message=res.message[:200])
                if res.feasible:
                    row["independent_violations"] = independent_check(scn, res.chain)
            rows.append(row)
            with store.open("a") as f:
                f.write(json.dumps(row) + "\n")
            print(f"{name:28s} {method:8s} {row.get('status', row['outcome']):10s} "
                  f"{row.get('solve_s') or 0:7.2f} s  {row.get('independent_violations', '')}", flush=True)
    solved = [r for r in rows if r.get("outcome") == "result"]
    claimed = [r for r in solved if "independent_violations" in r]
    summary = {
        "solves": len([r for r in rows if r.get("method") != "-"]),
        "crashes": sum(r.get("outcome") == "crash" for r in rows),
        "hangs": sum(r.get("outcome") == "hang" for r in rows),
        "claimed_feasible": len(claimed),
        "rejected_by_independent_check": sum(bool(r["independent_violations"]) for r in claimed),
        "statuses": {s: sum(r.get("status") == s for r in solved) for s in sorted({r.get("status") for r in solved})},
        "overruns_over_1s": sum((r.get("overrun_s") or 0) > 1.0 for r in solved),
        "max_overrun_s": max((r.get("overrun_s") or 0 for r in solved), default=0.0),
        "maps_not_drawn": sum(r.get("outcome") == "no map" for r in rows),
        "time_limit_s": args.time_limit,
    }
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
