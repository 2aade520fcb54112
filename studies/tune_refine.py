"""Select the refinement pipeline's quality criterion on the validation split.

    python -m studies.tune_refine [--split val] [--maps 0] [--slacks 0,0.01,0.03,0.05]
                                  [--out runs/tune_refine]

The paper fixes every quality criterion on the validation split. Here the criterion is
``RefineOptions.quality_slack``: the topology search runs when the longest hop exceeds the
straight-line bound by more than that fraction. Each map is solved once by the certified
``micp`` (SCIP) and then by ``arm2air`` from the coarse grid chain under every slack; the
chosen slack is the fastest (median time) whose bottleneck stays within 1 % of the
certified optimum on at least ``--quota`` of the maps. Writes ``results.csv`` (resumable),
``summary.csv`` and ``run.json``.
"""

from __future__ import annotations

import argparse
import logging
import statistics
from pathlib import Path

import arm2air_opt as ao

from ._runs import ResultsTable, format_table, write_run_info

FIELDS = ["map", "family", "seed", "slack", "feasible", "time_s", "gap_pct"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.tune_refine", description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=sorted(ao.SPLITS), default="val")
    p.add_argument("--maps", type=int, default=0, help="first K maps (default: all)")
    p.add_argument("--slacks", default="0,0.01,0.03,0.05", help="comma-separated quality slacks")
    p.add_argument("--quota", type=float, default=0.95, help="share of maps within 1 %% (default %(default)s)")
    p.add_argument("--time-limit", type=float, default=60.0)
    p.add_argument("--out", type=Path, default=Path("runs/tune_refine"))
    args = p.parse_args(argv)
    try:
        slacks = [float(s) for s in args.slacks.split(",") if s]
    except ValueError:
        raise SystemExit(f"error: --slacks: {args.slacks!r} is not a list of numbers") from None
    logging.getLogger("drake").setLevel(logging.WARNING)

    specs = ao.split_specs(args.split)
    specs = specs[: args.maps] if args.maps else specs
    write_run_info(args.out, "tune_refine", {"split": args.split, "maps": len(specs), "slacks": slacks,
                                             "quota": args.quota, "time_limit_s": args.time_limit})
    table = ResultsTable(args.out / "results.csv", FIELDS, key_fields=["map", "slack"])
    for i, (family, seed) in enumerate(specs):
        name = f"{args.split}/{i:03d}"
        todo = [s for s in slacks if not table.has(map=name, slack=f"{s:g}")]
        if not todo:
            continue
        scn = ao.generate_city(family, seed, split=args.split)
        certified = ao.solve(scn, method="micp", backend="scip", time_limit=args.time_limit)
        opt = float(scn.channel.capacity_bps(certified.solver["mi_longest_hop_m"])) \
            if certified.solver.get("certified") else None
        for slack in todo:
            res = ao.solve(scn, warm_start=ao.CoarseChainStart(), time_limit=args.time_limit,
                           options=ao.RefineOptions(quality_slack=slack))
            c_bot = res.metrics.c_bot_bps if res.feasible else 0.0
            table.add({"map": name, "family": family, "seed": seed, "slack": f"{slack:g}",
                       "feasible": res.feasible, "time_s": f"{res.timings_s['total']:.4f}",
                       "gap_pct": "" if opt is None else f"{100 * (1 - c_bot / opt):.4f}"})
        print(f"[{i + 1}/{len(specs)}] {name} {family} seed {seed}", flush=True)

    summary = []
    for slack in slacks:
        mine = [r for r in table.rows if r["slack"] == f"{slack:g}" and r["map"].startswith(args.split + "/")]
        gaps = [float(r["gap_pct"]) for r in mine if r["gap_pct"] != ""]
        summary.append({
            "slack": slack, "maps": len(mine),
            "time_median": statistics.median(float(r["time_s"]) for r in mine) if mine else float("nan"),
            "within": sum(g <= 1.0 for g in gaps) / len(gaps) if gaps else 0.0,
            "gap_max": max(gaps) if gaps else float("nan"),
        })
    print()
    print(format_table(summary, [("slack", "quality slack", "g"), ("maps", "maps", ""),
                                 ("time_median", "median time s", ".3f"), ("within", "share within 1 %", ".3f"),
                                 ("gap_max", "max gap %", ".3f")]))
    ok = [s for s in summary if s["within"] >= args.quota]
    chosen = min(ok, key=lambda s: s["time_median"]) if ok else max(summary, key=lambda s: s["within"])
    print(f"\nchosen quality_slack = {chosen['slack']:g}"
          + ("" if ok else f" (no slack reached the quota {args.quota:g}; the most accurate one)"))
    (args.out / "summary.csv").write_text(
        "slack,maps,time_median_s,share_within_1pct,gap_max_pct\n" + "".join(
            f"{s['slack']:g},{s['maps']},{s['time_median']:.4f},{s['within']:.4f},{s['gap_max']:.4f}\n"
            for s in summary), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
