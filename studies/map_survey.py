"""Survey of the built-in maps: generate each map, verify the straight-line chain and the
coarse grid-path chain, and tabulate the paper's metrics.

    python -m studies.map_survey [--split planning-test] [--maps 9] [--out runs/map_survey]

Writes ``results.csv`` (row by row; a rerun resumes), ``run.json``, ``summary.csv``,
``capacity.png`` (effective bottleneck per map and chain) and ``chains.png`` (planar and
3D views of the first maps).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import arm2air_opt as ao
from arm2air_opt import SPLITS, coarse_chain, generate_city, split_specs, straight_chain

from ._runs import ResultsTable, format_table, write_run_info

FIELDS = ["map", "family", "seed", "buildings", "method", "status", "feasible", "blocked_hops",
          "c_bot_mbps", "c_eff_mbps", "delay_ms", "length_m", "d_max_m", "time_s"]
METHODS = ("straight-line", "coarse-grid")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.map_survey", description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=sorted(SPLITS), default="planning-test")
    p.add_argument("--maps", type=int, default=None, help="first K maps of the split (default: all)")
    p.add_argument("--relays", type=int, default=7)
    p.add_argument("--out", type=Path, default=Path("runs/map_survey"))
    p.add_argument("--figure-maps", type=int, default=3, help="maps drawn in chains.png")
    args = p.parse_args(argv)

    specs = split_specs(args.split)[: args.maps]
    write_run_info(args.out, "map_survey", {"split": args.split, "maps": len(specs), "relays": args.relays})
    table = ResultsTable(args.out / "results.csv", FIELDS, key_fields=["map", "method"])
    drawn = []
    for i, (family, seed) in enumerate(specs):
        name = f"{args.split}/{i:03d}"
        t0 = time.perf_counter()
        scn = generate_city(family, seed, relays=args.relays, split=args.split)
        chains = _survey_map(scn, name, table)
        print(f"[{i + 1}/{len(specs)}] {name} {family} seed {seed}: {len(scn.buildings)} buildings, "
              f"{time.perf_counter() - t0:.2f} s", flush=True)
        if len(drawn) < args.figure_maps:
            drawn.append((scn, chains, f"{name} ({family})"))

    rows = [r for r in table.rows if r["map"].startswith(args.split)]
    print()
    print(format_table(rows, [("map", "map", ""), ("family", "family", ""), ("method", "chain", ""),
                              ("status", "status", ""), ("blocked_hops", "blocked", ""),
                              ("c_eff_mbps", "C_eff Mbit/s", ""), ("delay_ms", "delay ms", ""),
                              ("length_m", "length m", ""), ("d_max_m", "D_max m", "")]))
    summary = _summary(rows)
    print()
    print(format_table(summary, [("method", "chain", ""), ("feasible", "feasible", ""),
                                 ("c_eff_median", "median C_eff Mbit/s", ".3f"),
                                 ("delay_median", "median delay ms (feasible)", ".1f"),
                                 ("length_median", "median length m", ".2f")]))
    _write_summary(args.out / "summary.csv", summary)
    _plot_capacity(rows, args.out / "capacity.png")
    ao.plot_chains_grid(drawn, args.out / "chains.png")
    print(f"\nwrote {args.out}/results.csv, summary.csv, capacity.png, chains.png, run.json")
    return 0


def _survey_map(scn: ao.Scenario, name: str, table: ResultsTable) -> dict[str, np.ndarray]:
    chains = {}
    for method in METHODS:
        t0 = time.perf_counter()
        if method == "straight-line":
            chain = straight_chain(scn)
            metrics = ao.evaluate(scn, chain)
            status = ao.Status.FEASIBLE if metrics.feasible else ao.Status.INFEASIBLE
        else:
            result = coarse_chain(scn)
            chain, metrics, status = result.chain, result.metrics, result.status
        elapsed = time.perf_counter() - t0
        if chain is not None:
            chains[method] = chain
        if table.has(map=name, method=method):
            continue
        table.add({
            "map": name, "family": scn.provenance.family, "seed": scn.provenance.seed,
            "buildings": len(scn.buildings), "method": method, "status": status.value,
            "feasible": bool(metrics is not None and metrics.feasible),
            "blocked_hops": "" if metrics is None else int((~metrics.hop_los).sum()),
            "c_bot_mbps": "" if metrics is None else f"{metrics.c_bot_bps / 1e6:.3f}",
            "c_eff_mbps": "0.000" if metrics is None else f"{metrics.c_eff_bps / 1e6:.3f}",
            "delay_ms": "" if metrics is None else f"{metrics.delay_s * 1e3:.1f}",
            "length_m": "" if metrics is None else f"{metrics.length_m:.2f}",
            "d_max_m": "" if metrics is None else f"{metrics.d_max_m:.2f}",
            "time_s": f"{elapsed:.4f}",
        })
    return chains


def _summary(rows: list[dict]) -> list[dict]:
    out = []
    for method in METHODS:
        mine = [r for r in rows if r["method"] == method]
        feasible = [r for r in mine if r["feasible"] == "True"]
        out.append({
            "method": method,
            "feasible": f"{len(feasible)}/{len(mine)}",
            "c_eff_median": statistics.median(float(r["c_eff_mbps"]) for r in mine) if mine else float("nan"),
            "delay_median": statistics.median(float(r["delay_ms"]) for r in feasible) if feasible else float("nan"),
            "length_median": statistics.median(float(r["length_m"]) for r in feasible) if feasible else float("nan"),
        })
    return out


def _write_summary(path: Path, summary: list[dict]) -> None:
    path.write_text("method,feasible,c_eff_median_mbps,delay_median_ms,length_median_m\n" + "".join(
        f"{s['method']},{s['feasible']},{s['c_eff_median']:.3f},{s['delay_median']:.1f},{s['length_median']:.2f}\n"
        for s in summary), encoding="utf-8")


def _plot_capacity(rows: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure

    maps = sorted({r["map"] for r in rows})
    fig = Figure(figsize=(max(6.0, 0.7 * len(maps) + 2), 3.6), layout="constrained")
    ax = fig.add_subplot()
    width = 0.8 / len(METHODS)
    for k, method in enumerate(METHODS):
        values = [next((float(r["c_eff_mbps"]) for r in rows if r["map"] == m and r["method"] == method), 0.0)
                  for m in maps]
        ax.bar(np.arange(len(maps)) + (k - (len(METHODS) - 1) / 2) * width, values, width, label=method)
    ax.set_xticks(np.arange(len(maps)), [m.split("/")[-1] for m in maps])
    ax.set_xlabel("map")
    ax.set_ylabel("effective bottleneck [Mbit/s]")
    ax.set_title("Effective bottleneck capacity (0 = infeasible chain)")
    ax.legend()
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    raise SystemExit(main())
