"""Tracking study: follow a moving target with the relay chain, re-planning at every step.

    python -m studies.tracking [--quick] [--steps 50] [--dt 0.5] [--v-max 4] [--maps 2] [--fresh 2]
                               [--paths walk,vehicle,pass,loop] [--seed 0] [--out runs/tracking]
                               [--workers K] [--executor inline|local|ray] [--address HOST:PORT]

Maps: the first ``--maps`` comm-holdout and canyon (planning-test-hard) maps and ``--fresh``
fresh maps (``studies._fresh``: outside every split). On each, target paths of ``--steps``
steps ``--dt`` apart (``studies._track_paths``: a random walk at walking and at vehicle speed, a
straight pass behind the tallest building, a loop). Methods, each a whole track per task:

- ``arm2air``: ``ao.track`` (its light step from the previous chain under the speed limit);
- ``arm2air-cold``: a cold ``ao.solve`` at every step from the default start, no speed limit
  (the per-step reference; its relays may jump);
- ``impc-md``: ``ao.track(method="impc-md")``, IMPC-MD's own online MPC.

Reported per method: re-plan time of the steps after the deployment (median, p99, the rate
the median allows), steps connected (verified, within the speed limit), the bottleneck
against the cold per-step solve (its median ratio, and the share of steps within 3 % of it
among those where the cold chain lies within v_max dt of the previous tracked chain), top relay
speed, total relay travel; paired two-sided Wilcoxon tests of arm2air against IMPC-MD over the
tracks (steps connected, median bottleneck) and over the steps (bottleneck); all of it again
for the fresh maps' tracks alone (the maps no split holds, as benchmarks measure). What the reuse
across steps saves: the corridors built once per track against a build per step, and the
speed-limited NLP built once per process against a build per step.

Writes ``results.csv`` (one row per track and method), ``summary.md``, ``tracking_bottleneck.png``
(bottleneck over time per method, first tracks), ``track.json`` with ``scenario.json`` (the first
arm2air track: ``python -m arm2air_opt view scenario.json track.json --animate --out view.html``)
and ``run.json``; rows in ``rows.jsonl`` (a rerun resumes). Timings are of one worker process;
with several workers on few cores they include contention.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

import arm2air_opt as ao

from ._fresh import fresh_maps
from ._runs import Task, add_runner_arguments, format_table, run_tasks, runner_options, write_csv, write_run_info
from ._track_paths import PATH_KINDS, target_path

__all__ = ["METHODS", "compare", "main", "track_task"]

METHODS = ("arm2air", "arm2air-cold", "impc-md")
WITHIN = 0.03
FIELDS = ["track", "method", "steps", "connected", "replan_median_ms", "replan_p99_ms", "rate_hz",
          "c_bot_median_mbps", "speed_max_mps", "travel_m", "deploy_s"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.tracking", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="1 map of each source, 2 paths, 20 steps (for CI)")
    p.add_argument("--steps", type=int, default=None, help="steps per track (default 50; --quick: 20)")
    p.add_argument("--dt", type=float, default=0.5, help="seconds between steps (default %(default)s)")
    p.add_argument("--v-max", type=float, default=4.0, help="relay top speed, m/s (default %(default)s)")
    p.add_argument("--maps", type=int, default=None, help="comm-holdout and canyon maps each (default 2; --quick 1)")
    p.add_argument("--fresh", type=int, default=None, help="fresh maps (default 2; --quick 1)")
    p.add_argument("--paths", default=None, help="comma-separated path kinds (default all; --quick: walk,pass)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("runs/tracking"))
    add_runner_arguments(p)
    args = p.parse_args(argv)
    steps = args.steps or (20 if args.quick else 50)
    n_maps = args.maps if args.maps is not None else (1 if args.quick else 2)
    n_fresh = args.fresh if args.fresh is not None else (1 if args.quick else 2)
    kinds = [k for k in (args.paths or ("walk,pass" if args.quick else ",".join(PATH_KINDS))).split(",") if k]
    if steps < 2 or not (args.dt > 0 and args.v_max > 0) or any(k not in PATH_KINDS for k in kinds):
        raise SystemExit(f"error: need --steps >= 2, positive --dt and --v-max, --paths of {list(PATH_KINDS)}")
    maps = {}
    for split in ("comm-holdout", "planning-test-hard"):
        for i, scn in enumerate(ao.split_scenarios(split)[:n_maps]):
            maps[f"{split}/{i:03d}"] = scn
    for i, scn in enumerate(fresh_maps(n_fresh, args.seed + 28, families=("downtown", "canyon"))):
        maps[f"fresh/{i:03d}"] = scn
    rng = np.random.default_rng(args.seed)
    tracks = {f"{name}:{kind}": (scn, target_path(scn, kind, steps, args.dt, rng))
              for name, scn in maps.items() for kind in kinds}
    write_run_info(args.out, "tracking", {"maps": list(maps), "paths": kinds, "steps": steps, "dt": args.dt,
                                          "v_max": args.v_max, "methods": list(METHODS), "seed": args.seed})
    tasks = [Task("tracking", name, method, "studies.tracking:track_task", seed=args.seed,
                  options={"method": method, "dt": args.dt, "v_max": args.v_max},
                  data={"scenario": ao.scenario_to_dict(scn), "path": path.tolist()}, budget_s=60.0 * steps)
             for name, (scn, path) in tracks.items() for method in METHODS]
    rows = run_tasks(tasks, args.out, **runner_options(args))
    by = {(r["map"], r["method"]): r["out"] for r in rows if r["out"]}
    flat, text = compare(by, list(tracks), args.dt, args.v_max)
    fresh = [n for n in tracks if n.startswith("fresh/")]
    if fresh and len(fresh) < len(tracks):
        # the targets are measured on maps outside every split: their figures apart
        text += "\n\n" + compare(by, fresh, args.dt, args.v_max)[1].replace(
            "## Tracking study:", "## Fresh maps only (outside every split):", 1)
    write_csv(args.out / "results.csv", flat, FIELDS)
    print()
    print(text)
    (args.out / "summary.md").write_text(text + "\n", encoding="utf-8")
    _outputs(by, tracks, args)
    print(f"\nwrote {args.out}/results.csv, summary.md, tracking_bottleneck.png, track.json, scenario.json, run.json")
    return 0


def track_task(task: dict) -> dict:
    """One whole track of one method (see the module docstring), as plain data."""
    opts, data = task["options"], task["data"]
    scn = ao.scenario_from_dict(data["scenario"])
    path = np.asarray(data["path"], dtype=float)
    dt, v_max, method = float(opts["dt"]), float(opts["v_max"]), opts["method"]
    ao.default_warm_start()                       # its first load is the worker's start-up
    reuse = {}
    if method == "arm2air":
        steps = [dataclasses.replace(scn, target=t) for t in path[:3]]
        t0 = time.perf_counter()
        ao.free_space_corridors(steps[1])         # a fresh scenario object: not cached
        reuse["corridors_per_step_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        ao.RefinementNLP(scn.relays, 6, speed_limit=True)
        reuse["nlp_build_s"] = time.perf_counter() - t0
    if method == "arm2air-cold":
        return _cold(scn, path, dt) | {"reuse": reuse}
    tr = ao.track(scn, path, dt=dt, v_max=v_max, method=method, rng=int(task.get("seed", 0)))
    stages: dict[str, float] = {}
    for r in tr.results[1:]:
        for k, v in r.timings_s.items():
            stages[k] = stages.get(k, 0.0) + v
    return {"status": "done", "steps": len(tr.results), "feasible": tr.connected.tolist(),
            "c_bot_bps": tr.bottleneck_bps.tolist(), "solve_s": tr.solve_s.tolist(), "chains": tr.chains.tolist(),
            "paths": [r.solver.track_path for r in tr.results], "stage_s": stages,
            "reuse": {**tr.reuse, **reuse}, "track": tr.to_dict() if method == "arm2air" else None}


def _cold(scn: ao.Scenario, path: np.ndarray, dt: float) -> dict:
    steps = [dataclasses.replace(scn, target=t) for t in path]
    feasible, c_bot, times, chains = [], [], [], []
    for s in steps:
        t0 = time.perf_counter()
        res = ao.solve(s, time_limit=10.0)
        times.append(time.perf_counter() - t0)
        feasible.append(bool(res.feasible))
        c_bot.append(float(res.metrics.c_bot_bps) if res.feasible else 0.0)
        chains.append(res.chain.tolist() if res.chain is not None else None)
    return {"status": "done", "steps": len(steps), "feasible": feasible, "c_bot_bps": c_bot, "solve_s": times,
            "chains": chains, "paths": ["cold"] * len(steps), "stage_s": {}}


def _summary_row(name: str, method: str, out: dict, dt: float) -> dict:
    later = np.asarray(out["solve_s"][1:])
    chains = out["chains"]
    moves = [np.linalg.norm(np.asarray(b)[1:-1] - np.asarray(a)[1:-1], axis=1)
             for a, b in zip(chains[:-1], chains[1:]) if a is not None and b is not None]
    moves = np.array(moves) if moves else np.zeros((0, 1))
    return {"track": name, "method": method, "steps": out["steps"], "connected": int(sum(out["feasible"])),
            "replan_median_ms": float(np.median(later) * 1e3), "replan_p99_ms": float(np.percentile(later, 99) * 1e3),
            "rate_hz": float(1.0 / np.median(later)), "c_bot_median_mbps": float(np.median(out["c_bot_bps"]) / 1e6),
            "speed_max_mps": float(moves.max() / dt) if moves.size else 0.0, "travel_m": float(moves.sum()),
            "deploy_s": float(out["solve_s"][0])}


def _within(warm: dict, cold: dict, radius: float) -> tuple[int, int, list[float]]:
    """Steps where the cold chain lies within ``radius`` of the previous tracked chain, those of
    them where the tracked bottleneck is within WITHIN of the cold one, and every step's ratio."""
    reach = ok = 0
    ratios = []
    for k in range(1, warm["steps"]):
        cold_c, mine = cold["c_bot_bps"][k], warm["c_bot_bps"][k]
        if cold_c > 0:
            ratios.append(mine / cold_c)
        if cold["chains"][k] is None or not cold["feasible"][k]:
            continue
        gap = np.linalg.norm(np.asarray(cold["chains"][k])[1:-1] - np.asarray(warm["chains"][k - 1])[1:-1], axis=1)
        if gap.max() <= radius * (1 + 1e-6):
            reach += 1
            ok += mine >= (1 - WITHIN) * cold_c
    return reach, ok, ratios


def _wilcoxon(a, b) -> tuple[int, float]:
    from scipy.stats import wilcoxon

    d = np.asarray(a, float) - np.asarray(b, float)
    nonzero = int(np.count_nonzero(np.abs(d) > 1e-9))
    if not nonzero:
        return 0, math.nan
    return nonzero, float(wilcoxon(d, alternative="two-sided", zero_method="wilcox").pvalue)


def compare(by: dict, names: list[str], dt: float, v_max: float) -> tuple[list[dict], str]:
    """The rows of results.csv and the report (see the module docstring)."""
    radius = v_max * dt
    flat = [_summary_row(n, m, by[(n, m)], dt) for n in names for m in METHODS if (n, m) in by]
    parts = [f"## Tracking study: {len(names)} tracks, dt {dt:g} s, v_max {v_max:g} m/s "
             f"(at most {radius:g} m per step)", ""]
    agg = []
    for m in METHODS:
        outs = [(n, by[(n, m)]) for n in names if (n, m) in by]
        if not outs:
            continue
        later = np.concatenate([np.asarray(o["solve_s"][1:]) for _, o in outs])
        reach = ok = 0
        ratios: list[float] = []
        for n, o in outs:
            if (n, "arm2air-cold") in by:
                r, k, rs = _within(o, by[(n, "arm2air-cold")], radius)
                reach, ok, ratios = reach + r, ok + k, ratios + rs
        steps = sum(o["steps"] for _, o in outs)
        connected = sum(sum(o["feasible"]) for _, o in outs)
        agg.append({"method": m, "tracks": len(outs), "steps": steps, "connected": f"{connected}/{steps}",
                    "replan_median_ms": f"{np.median(later) * 1e3:.1f}",
                    "replan_p99_ms": f"{np.percentile(later, 99) * 1e3:.1f}", "rate_hz": f"{1 / np.median(later):.1f}",
                    "c_bot_median_mbps": f"{np.median(np.concatenate([o['c_bot_bps'] for _, o in outs])) / 1e6:.3f}",
                    "ratio_to_cold": f"{np.median(ratios):.3f}" if ratios else "",
                    "within_3pct": f"{ok}/{reach}" if reach and m != "arm2air-cold" else "",
                    "speed_max_mps": f"{max(r['speed_max_mps'] for r in flat if r['method'] == m):.2f}",
                    "travel_median_m": f"{np.median([r['travel_m'] for r in flat if r['method'] == m]):.1f}"})
    parts.append(format_table(agg, [(k, k, "") for k in agg[0]] if agg else []))
    pairs = [n for n in names if (n, "arm2air") in by and (n, "impc-md") in by]
    if pairs:
        a, b = [by[(n, "arm2air")] for n in pairs], [by[(n, "impc-md")] for n in pairs]
        conn = _wilcoxon([sum(x["feasible"]) for x in a], [sum(x["feasible"]) for x in b])
        med = _wilcoxon([np.median(x["c_bot_bps"]) for x in a], [np.median(x["c_bot_bps"]) for x in b])
        per = _wilcoxon(np.concatenate([x["c_bot_bps"] for x in a]), np.concatenate([x["c_bot_bps"] for x in b]))
        more = sum(sum(x["feasible"]) > sum(y["feasible"]) for x, y in zip(a, b))
        higher = sum(np.median(x["c_bot_bps"]) > np.median(y["c_bot_bps"]) for x, y in zip(a, b))
        parts += ["", "Paired two-sided Wilcoxon, arm2air (warm) against IMPC-MD online:",
                  f"- steps connected per track: arm2air more on {more} of {len(pairs)} tracks, {conn[0]} nonzero, "
                  f"p = {conn[1]:.4g}",
                  f"- median bottleneck per track: arm2air higher on {higher} of {len(pairs)}, p = {med[1]:.4g}",
                  f"- bottleneck per step (pooled, steps of a track are not independent): {per[0]} nonzero pairs, "
                  f"p = {per[1]:.4g}"]
    reuse = [by[(n, "arm2air")].get("reuse") or {} for n in names if (n, "arm2air") in by]
    if reuse:
        once = np.median([r.get("corridors_once_s", math.nan) for r in reuse])
        per_step = np.median([r.get("corridors_per_step_s", math.nan) for r in reuse])
        nlp = np.median([r.get("nlp_build_s", math.nan) for r in reuse])
        stages: dict[str, float] = {}
        count = 0
        for n in names:
            if (n, "arm2air") in by:
                count += by[(n, "arm2air")]["steps"] - 1
                for k, v in by[(n, "arm2air")]["stage_s"].items():
                    stages[k] = stages.get(k, 0.0) + v
        parts += ["", f"Reuse across steps (medians over tracks): corridors built once {once * 1e3:.1f} ms per track, "
                  f"against {per_step * 1e3:.1f} ms per step when built per step; the speed-limited NLP built once "
                  f"per process ({nlp * 1e3:.0f} ms a build) instead of per step.",
                  "arm2air re-plan time per stage (mean ms per step): "
                  + ", ".join(f"{k} {v / max(count, 1) * 1e3:.2f}"
                              for k, v in sorted(stages.items(), key=lambda kv: -kv[1]))]
    return flat, "\n".join(parts)


def _outputs(by: dict, tracks: dict, args) -> None:
    panels = {}
    for name in list(tracks)[:4]:
        series = {m: (np.arange(by[(name, m)]["steps"]) * args.dt, by[(name, m)]["c_bot_bps"])
                  for m in METHODS if (name, m) in by}
        if series:
            panels[name] = series
    if panels:
        scn = next(iter(tracks.values()))[0]
        ao.plot_bottleneck_over_time(panels, args.out / "tracking_bottleneck.png", c_min_bps=scn.channel.min_rate_bps)
    first = next((n for n in tracks if (n, "arm2air") in by and by[(n, "arm2air")].get("track")), None)
    if first is not None:
        ao.save_scenario(tracks[first][0], args.out / "scenario.json")
        ao.Track.from_dict(by[(first, "arm2air")]["track"]).to_json(args.out / "track.json")


if __name__ == "__main__":
    raise SystemExit(main())
