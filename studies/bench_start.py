"""Which warm start earns its place: the same pipeline from each start, on fresh maps.

    python -m studies.bench_start [--seed 24] [--relays 7,10,12,15] [--maps 5] [--hard-maps 6]
                                  [--time-limit 30] [--out runs/bench_start] [--per-map] [--quick]

Maps are drawn with seeds outside every split (``studies._fresh``): a general set (``--maps``
per relay count of ``--relays``, all five families in turn) and a hard set (``--hard-maps``
each of canyon at 10 relays, downtown at 15 and highclutter at 12). In one process, each map
is solved by ``ao.solve`` (default method and options) from each start: ``learned`` (the
default start, the transformer), ``straight`` (the evenly spaced chain), ``coarse`` (the coarse
grid route) and ``aligned`` (the aligned arm prior); the order of the starts rotates by one per
map, so each start runs in each position equally often. Every solve gets a fresh copy of the
map (corridors and the learned start's features are cached per scenario object, so a later
solve of the same object would skip work the first paid for). Before the first timed solve of
each relay count, one untimed solve per start (and one ``micp``) loads the model, the
library, the NLP of that size and the helper process. Then ``micp`` (SCIP, within
``--time-limit``) gives the reference's last candidate.

Per set and start: median and p90 solve time, wall and CPU (this process and its helper
processes, which run the topology search: on a loaded machine CPU time is the figure to
trust), feasible maps, topology searches (``res.solver.topology_search``), wins (the start
with the best chain of the map; ties within 0.1 % go to the less CPU time), and the quality:
the bottleneck against the best verified chain known for the map (the best over all starts
and ``micp``; certified where ``micp`` says optimal), its median and worst, and the share of
maps within 99 %. Then the learned model's own output against that chain (see
``studies._start_metrics.model_metrics``): relay RMSE of the top-1 and of the straight chain,
the side on which each building in the way is passed, the bottleneck after one
fixed-assignment polish, whether the top-1 is the best of the K hypotheses, and the spread of
the score head's probabilities. Rows go to ``OUT/rows.jsonl`` as each map ends (a rerun with
the same options and code resumes); tables to ``summary.csv`` and ``model.csv``; config,
seed, versions, host, date and the load average to ``run.json``.

Runtime on a shared two-core machine (load average 2 to 6): full mode (20 + 18 maps, 30 s
limit) 19 to 20 min, of which ``micp`` takes 15 to 16 (it uses its whole limit on most maps
of 10 or more relays); ``--quick`` (three 5-relay maps and one canyon map at 7 relays, 5 s
limit) about 20 s.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
from pathlib import Path

import numpy as np

import arm2air_opt as ao

from ._fresh import fresh_maps
from ._runs import code_digest, format_table, parse_counts, write_csv, write_run_info
from ._start_metrics import model_metrics
from ._start_solves import START_NAMES, load_starts, solve_map, warm_up
from ._store import Store, digest, read_rows, write_atomic

__all__ = ["HARD_SET", "main", "model_summary", "summarise"]

HARD_SET = (("canyon", 10), ("downtown", 15), ("highclutter", 12))
_QUICK = {"relays": "5", "maps": 3, "hard": (("canyon", 7),), "hard_maps": 1, "time_limit": 5.0}
_WITHIN = 0.99


def _p90(values) -> float:
    return float(np.percentile(values, 90)) if len(values) else float("nan")


def _median(values) -> float:
    return float(statistics.median(values)) if len(values) else float("nan")


def _draw(args, hard) -> list[tuple[str, ao.Scenario]]:
    maps = []
    for relays in parse_counts(args.relays, "--relays", least=1) if args.maps else []:
        maps += [("general", s) for s in fresh_maps(args.maps, args.seed * 1000 + relays, relays=relays)]
    for k, (family, relays) in enumerate(hard if args.hard_maps else ()):
        maps += [("hard", s) for s in fresh_maps(args.hard_maps, args.seed * 1000 + 500 + k, (family,),
                                                  relays=relays)]
    return maps


def _groups(rows: list[dict]) -> list[tuple[str, list[dict]]]:
    """Each set, and the general set by relay count."""
    out = [(name, [r for r in rows if r["set"] == name]) for name in ("general", "hard")]
    counts = sorted({r["relays"] for r in rows if r["set"] == "general"})
    if len(counts) > 1:
        out += [(f"general N={n}", [r for r in rows if r["set"] == "general" and r["relays"] == n]) for n in counts]
    return [(name, rs) for name, rs in out if rs]


def summarise(rows: list[dict]) -> list[dict]:
    """One row per (group, start) and one for ``micp`` (see the module's doc)."""
    table = []
    for group, rs in _groups(rows):
        certified = sum(r["certified"] for r in rs)
        proven = sum(r["micp"]["certified"] for r in rs)
        for start in (*START_NAMES, "micp"):
            runs = [r["micp"] if start == "micp" else r["starts"][start] for r in rs]
            quality = [r["quality"] for r in runs if r["quality"] is not None]
            table.append({
                "set": group, "start": start, "maps": len(rs), "feasible": sum(r["feasible"] for r in runs),
                "wall_median_s": _median([r["wall_s"] for r in runs]), "wall_p90_s": _p90([r["wall_s"] for r in runs]),
                "cpu_median_s": _median([r["cpu_s"] for r in runs]), "cpu_p90_s": _p90([r["cpu_s"] for r in runs]),
                "topology": sum(r["topology_search"] for r in runs),
                "wins": sum(r["winner"] == start for r in rs) if start != "micp" else 0,
                "within_99": sum(q >= _WITHIN for q in quality),
                "quality_median": _median(quality), "quality_worst": min(quality, default=float("nan")),
                "certified_maps": certified, "corridor_proven_maps": proven,
            })
    return table


def model_summary(rows: list[dict]) -> list[dict]:
    """The learned model's own metrics per group (maps with a feasible best chain)."""
    table = []
    for group, rs in _groups(rows):
        ms = [(r["model"], r["best_bps"]) for r in rs if r.get("model")]
        if not ms:
            continue
        m = [x for x, _ in ms]
        parts = sum(x["parts_in_way"] for x in m)
        with_parts = [x for x in m if x["parts_in_way"]]
        probs = [p for x in m for p in x["probabilities"]]
        table.append({
            "set": group, "maps": len(m), "k": m[0]["k"],
            "rmse_top1_m": float(np.mean([x["rmse_top1_m"] for x in m])),
            "rmse_first_m": float(np.mean([x["rmse_first_m"] for x in m])),
            "rmse_best_of_k_m": float(np.mean([x["rmse_best_m"] for x in m])),
            "rmse_straight_m": float(np.mean([x["rmse_straight_m"] for x in m])),
            "top1_closer": sum(x["rmse_top1_m"] < x["rmse_straight_m"] for x in m),
            "top1_best_of_k": sum(x["top1_best_of_k"] for x in m),
            "first_best_of_k": sum(x["first_best_of_k"] for x in m),
            "parts_in_way": parts,
            "side_top1": sum(x["side_top1_agree"] for x in m),
            "side_straight": sum(x["side_straight_agree"] for x in m),
            "side_any_of_k": sum(x["side_any_of_k_agree"] for x in m),
            "side_top1_through": sum(x["side_top1_through"] for x in m),
            "maps_with_parts": len(with_parts),
            "all_sides_top1": sum(x["side_top1_agree"] == x["parts_in_way"] for x in with_parts),
            "all_sides_straight": sum(x["side_straight_agree"] == x["parts_in_way"] for x in with_parts),
            "polish_top1_median": _median([x["polish_top1_bps"] / b for x, b in ms]),
            "polish_straight_median": _median([x["polish_straight_bps"] / b for x, b in ms]),
            "polish_top1_better": sum(x["polish_top1_bps"] > x["polish_straight_bps"] * (1 + 1e-3) for x in m),
            "polish_straight_better": sum(x["polish_straight_bps"] > x["polish_top1_bps"] * (1 + 1e-3) for x in m),
            "polish_top1_best_of_k": sum(x["polish_top1_best_of_k"] for x in m),
            "prob_min": min(probs, default=float("nan")), "prob_max": max(probs, default=float("nan")),
            "top_prob_median": _median([max(x["probabilities"]) for x in m if x["probabilities"]]),
        })
    return table


def _print_tables(rows: list[dict], out: Path) -> None:
    summary = summarise(rows)
    print("\nper set and start: solve time (s, wall and CPU), topology searches, wins, quality against the "
          "best verified chain known (certified: maps where micp says optimal; SCIP proven: where it proved the "
          "corridor model's optimum, which the free hops may pass)")
    print(format_table(summary, [
        ("set", "set", ""), ("start", "start", ""), ("maps", "maps", ""), ("feasible", "feas", ""),
        ("wall_median_s", "wall med", ".3f"), ("wall_p90_s", "wall p90", ".3f"), ("cpu_median_s", "CPU med", ".3f"),
        ("cpu_p90_s", "CPU p90", ".3f"), ("topology", "topo", ""), ("wins", "wins", ""),
        ("within_99", ">=99 %", ""), ("quality_median", "q med", ".4f"), ("quality_worst", "q worst", ".4f"),
        ("certified_maps", "certified", ""), ("corridor_proven_maps", "SCIP proven", "")]))
    write_csv(out / "summary.csv", summary, list(summary[0]))
    model = model_summary(rows)
    if not model:
        print("\nno learned-model metrics (arm2air_learn or torch unavailable, or no feasible chain)")
        return
    print("\nthe learned model's direct output against the best chain: relay RMSE (mean, m) of the score head's "
          "top-1, the pipeline's first, the best of K and the straight chain; top-1 closer than straight; top-1 "
          "best of K by RMSE; side agreement on the building parts in the way (top-1 / straight / any of K, "
          "parts; parts top-1 goes through where the best passes beside; maps where every part matches); "
          "quality after one fixed-assignment polish (median, top-1 / straight; maps where each is better); "
          "score-head probabilities")
    print(format_table(model, [
        ("set", "set", ""), ("maps", "maps", ""), ("rmse_top1_m", "top-1", ".2f"), ("rmse_first_m", "first", ".2f"),
        ("rmse_best_of_k_m", "best K", ".2f"), ("rmse_straight_m", "straight", ".2f"), ("top1_closer", "closer", ""),
        ("top1_best_of_k", "top1=best", ""), ("parts_in_way", "parts", ""), ("side_top1", "side t1", ""),
        ("side_straight", "side str", ""), ("side_any_of_k", "side any K", ""),
        ("side_top1_through", "t1 through", ""), ("all_sides_top1", "maps t1", ""),
        ("all_sides_straight", "maps str", ""), ("maps_with_parts", "of", ""),
        ("polish_top1_median", "pol t1", ".4f"), ("polish_straight_median", "pol str", ".4f"),
        ("polish_top1_better", "t1>str", ""), ("polish_straight_better", "str>t1", ""),
        ("polish_top1_best_of_k", "pol t1=best", ""), ("prob_min", "p min", ".3f"), ("prob_max", "p max", ".3f"),
        ("top_prob_median", "p top med", ".3f")]))
    write_csv(out / "model.csv", model, list(model[0]))


def _check(args) -> None:
    if args.seed < 0:
        raise SystemExit(f"error: --seed: {args.seed} must be at least 0")
    if args.maps < 0:
        raise SystemExit(f"error: --maps: {args.maps} must be at least 0")
    if args.hard_maps < 0:
        raise SystemExit(f"error: --hard-maps: {args.hard_maps} must be at least 0")
    if not args.time_limit > 0:
        raise SystemExit(f"error: --time-limit: {args.time_limit} must be positive")
    if not parse_counts(args.relays, "--relays", least=1) and args.maps:
        raise SystemExit(f"error: --relays: {args.relays!r} names no relay count")
    if not args.maps and not args.hard_maps:
        raise SystemExit("error: --maps and --hard-maps: both 0, no map to solve")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_start", description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=24, help="draws the maps (seeds outside every split)")
    p.add_argument("--relays", default=None, help="relay counts of the general set (default 7,10,12,15)")
    p.add_argument("--maps", type=int, default=None, help="general maps per relay count (default 5; 0: none)")
    p.add_argument("--hard-maps", type=int, default=None, help="hard maps per kind (default 6; 0: none)")
    p.add_argument("--time-limit", type=float, default=None, help="seconds per solve, micp's too (default 30)")
    p.add_argument("--out", type=Path, default=Path("runs/bench_start"))
    p.add_argument("--per-map", action="store_true", help="print one line per map")
    p.add_argument("--quick", action="store_true", help="three 5-relay maps and one canyon map, 5 s limit")
    args = p.parse_args(argv)
    full = {"relays": "7,10,12,15", "maps": 5, "hard": HARD_SET, "hard_maps": 6, "time_limit": 30.0}
    preset = _QUICK if args.quick else full
    for key in ("relays", "maps", "hard_maps", "time_limit"):
        if getattr(args, key) is None:
            setattr(args, key, preset[key])
    _check(args)
    maps = _draw(args, preset["hard"])
    config = {"seed": args.seed, "quick": args.quick, "relays": args.relays, "maps": args.maps,
              "hard_set": [list(h) for h in preset["hard"]], "hard_maps": args.hard_maps,
              "time_limit": args.time_limit, "starts": list(START_NAMES), "refine": "RefineOptions() defaults",
              "maps_drawn": [[name, s.provenance.family, s.provenance.seed, s.relays] for name, s in maps],
              "load_average_start": list(os.getloadavg()), "cpus": os.cpu_count()}
    write_run_info(args.out, "bench_start", config)
    starts, provider = load_starts()
    key = {"time_limit": args.time_limit, "code": code_digest()}
    done_counts: set[int] = set()
    with Store(args.out) as store:
        for i, (name, scn) in enumerate(maps):
            row_id = digest(key | {"set": name, "family": scn.provenance.family, "seed": scn.provenance.seed,
                                   "relays": scn.relays})
            if store.has(row_id):
                continue
            if scn.relays not in done_counts:
                warm_up(scn, starts, args.time_limit, micp=not done_counts)
                done_counts.add(scn.relays)
            order = START_NAMES[i % len(START_NAMES):] + START_NAMES[:i % len(START_NAMES)]
            row = {"id": row_id, "set": name, "family": scn.provenance.family, "seed": scn.provenance.seed,
                   "relays": scn.relays} | solve_map(scn, starts, order, args.time_limit)
            if provider is not None and row["best_chain"] is not None:
                row["model"] = model_metrics(scn, provider, np.asarray(row["best_chain"]), args.time_limit)
            store.add(row)
            if args.per_map:
                q = " ".join(f"{s} {row['starts'][s]['quality'] or 0:.4f}/{row['starts'][s]['cpu_s']:.2f}s"
                             for s in START_NAMES)
                print(f"{name:7s} {scn.provenance.family:11s} {scn.provenance.seed:9d} N={scn.relays:2d}  {q}  "
                      f"micp {row['micp']['status']}  winner {row['winner']}", flush=True)
    wanted = {digest(key | {"set": n, "family": s.provenance.family, "seed": s.provenance.seed, "relays": s.relays})
              for n, s in maps}
    rows = [r for r in read_rows(args.out) if r["id"] in wanted]
    _print_tables(rows, args.out)
    info_path = args.out / "run.json"
    info = json.loads(info_path.read_text(encoding="utf-8"))
    info["config"]["load_average_end"] = list(os.getloadavg())
    write_atomic(info_path, json.dumps(info, indent=2, default=str) + "\n")
    print(f"\n{len(rows)} maps; load average (1, 5, 15 min) at the start {config['load_average_start']}, at the end "
          f"{info['config']['load_average_end']} on {os.cpu_count()} CPUs; wrote {args.out}/summary.csv, model.csv, "
          f"rows.jsonl, run.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
