"""Warm-start study: how much a good start saves the refinement, at equal quality.

    python -m studies.warmstart [--split planning-test] [--maps 3] [--out runs/warmstart]
                                [--backends scip,highs] [--time-limit 60]

On each map the corridor model is first solved cold by the exact backend (``micp`` with
``scip``): its longest hop is the certified optimum, the yardstick of every gap. Then each
start is refined:

- ``cold-nlp``: IPOPT from the straight line alone (``method="nlp"``);
- ``cold-micp/<backend>``: the corridor model cold, per backend, then the NLP polish;
- ``warm-coarse``: the ``arm2air`` pipeline from the coarse grid chain;
- ``warm-aligned``: the ``arm2air`` pipeline from the best aligned arm skeleton;
- ``warm-learned``: the ``arm2air`` pipeline from the transformer's prediction;
- ``fixed-assignment``: the fast path alone (no topology search) from the certified chain,
  i.e. a start whose corridor assignment is right.

The last two rows appear when ``arm2air_learn`` and its shipped data are installed.
Prints one table (median time, IPOPT iterations, mixed-integer time and nodes, bottleneck
capacity, gap to the certified optimum, feasible count) and writes ``results.csv`` (row by
row; a rerun resumes), ``summary.csv``, ``warmstart.png`` and ``run.json``.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import time
from pathlib import Path

import numpy as np

import arm2air_opt as ao

from ._runs import ResultsTable, format_table, write_run_info

FIELDS = ["map", "family", "seed", "start", "status", "feasible", "time_s", "nlp_iterations", "mi_time_s",
          "mi_nodes", "topology_search", "c_bot_mbps", "d_max_m", "delay_ms", "move_m", "opt_c_bot_mbps",
          "gap_pct", "message"]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.warmstart", description=__doc__.split("\n\n")[0])
    p.add_argument("--split", choices=sorted(ao.SPLITS), default="planning-test")
    p.add_argument("--maps", type=int, default=3, help="first K maps of the split (default %(default)s; 0 = all)")
    p.add_argument("--backends", default="scip,highs",
                   help="comma-separated cold mixed-integer backends (of %s; default %%(default)s)" % ",".join(ao.BACKENDS))
    p.add_argument("--time-limit", type=float, default=60.0, help="seconds per solve (default %(default)s)")
    p.add_argument("--out", type=Path, default=Path("runs/warmstart"))
    args = p.parse_args(argv)
    backends = [b for b in args.backends.split(",") if b]
    for b in backends:
        if b not in ao.BACKENDS:
            raise SystemExit(f"error: --backends: {b!r} is not one of {list(ao.BACKENDS)}")
    logging.getLogger("drake").setLevel(logging.WARNING)

    specs = ao.split_specs(args.split)
    specs = specs[: args.maps] if args.maps else specs
    starts = _optional_starts()
    write_run_info(args.out, "warmstart", {
        "split": args.split, "maps": len(specs), "backends": backends, "time_limit_s": args.time_limit,
        "optional_starts": sorted(starts), "options": repr(ao.RefineOptions()),
    })
    table = ResultsTable(args.out / "results.csv", FIELDS, key_fields=["map", "start"])
    for i, (family, seed) in enumerate(specs):
        name = f"{args.split}/{i:03d}"
        scn = ao.generate_city(family, seed, split=args.split)
        t0 = time.perf_counter()
        _study_map(scn, name, table, backends, starts, args.time_limit)
        print(f"[{i + 1}/{len(specs)}] {name} {family} seed {seed}: {time.perf_counter() - t0:.1f} s", flush=True)

    rows = [r for r in table.rows if r["map"].startswith(args.split + "/")]
    summary = _summary(rows)
    print()
    print(format_table(summary, [
        ("start", "start", ""), ("feasible", "feasible", ""), ("time_median", "median time s", ".3f"),
        ("iterations_median", "IPOPT iters", ".0f"), ("mi_time_median", "MI time s", ".3f"),
        ("mi_nodes_median", "MI nodes", ".0f"), ("c_bot_median", "C_bot Mbit/s", ".3f"),
        ("gap_median", "gap %", ".3f"), ("gap_max", "max gap %", ".3f"), ("within_1pct", "within 1 %", ""),
    ]))
    _write_summary(args.out / "summary.csv", summary)
    _plot(summary, rows, args.out / "warmstart.png")
    print(f"\nwrote {args.out}/results.csv, summary.csv, warmstart.png, run.json")
    return 0


def _optional_starts() -> dict[str, object]:
    """The learned side's starts, when it is installed with its shipped data."""
    starts = {}
    try:
        import arm2air_learn as al
    except ImportError as exc:
        print(f"note: arm2air_learn unavailable ({exc}); no aligned or learned rows")
        return starts
    for key, factory in (("warm-aligned", "default_aligned_start"), ("warm-learned", "default_learned_start")):
        try:
            starts[key] = getattr(al, factory)()
        except Exception as exc:  # optional rows; say why they are missing
            print(f"note: {key} unavailable ({type(exc).__name__}: {exc})")
    return starts


def _study_map(scn, name, table: ResultsTable, backends, starts, time_limit) -> None:
    def record(start: str, res: ao.Result, opt_bps: float | None) -> None:
        m = res.metrics
        mi = res.solver.get("mi", [])
        c_bot = m.c_bot_bps if m is not None and m.feasible else 0.0
        table.add({
            "map": name, "family": scn.provenance.family, "seed": scn.provenance.seed, "start": start,
            "status": res.status.value, "feasible": res.feasible, "time_s": f"{res.timings_s.get('total', 0):.4f}",
            "nlp_iterations": res.solver.get("nlp_iterations", 0),
            "mi_time_s": f"{sum(s['time_s'] for s in mi):.4f}" if mi else "",
            "mi_nodes": sum(s["nodes"] or 0 for s in mi) if mi else "",
            "topology_search": bool(res.solver.get("topology_search", False)),
            "c_bot_mbps": f"{c_bot / 1e6:.4f}",
            "d_max_m": "" if m is None else f"{m.d_max_m:.4f}",
            "delay_ms": "" if m is None or not m.feasible else f"{m.delay_s * 1e3:.2f}",
            "move_m": "" if m is None or m.move_m is None else f"{m.move_m:.3f}",
            "opt_c_bot_mbps": "" if opt_bps is None else f"{opt_bps / 1e6:.4f}",
            "gap_pct": "" if opt_bps is None else f"{100 * (1 - c_bot / opt_bps):.4f}",
            "message": res.message[:200],
        })

    keys = ["cold-micp/scip", *(f"cold-micp/{b}" for b in backends), "cold-nlp", "warm-coarse", *starts,
            "fixed-assignment"]
    if all(table.has(map=name, start=k) for k in keys):
        return                                                    # done in an earlier run
    # The yardstick: the certified optimum of the corridor model (exact backend).
    certified = ao.solve(scn, method="micp", backend="scip", time_limit=time_limit)
    opt_m = certified.solver.get("mi_longest_hop_m") if certified.solver.get("certified") else None
    opt_bps = None if opt_m is None else float(scn.channel.capacity_bps(opt_m))
    if not table.has(map=name, start="cold-micp/scip"):
        record("cold-micp/scip", certified, opt_bps)
    for backend in backends:
        if backend != "scip" and not table.has(map=name, start=f"cold-micp/{backend}"):
            record(f"cold-micp/{backend}", ao.solve(scn, method="micp", backend=backend, time_limit=time_limit), opt_bps)
    runs = {
        "cold-nlp": lambda: ao.solve(scn, method="nlp", warm_start=ao.StraightLineStart(), time_limit=time_limit),
        "warm-coarse": lambda: ao.solve(scn, warm_start=ao.CoarseChainStart(), time_limit=time_limit),
    }
    for key, start in starts.items():
        runs[key] = lambda start=start: ao.solve(scn, warm_start=start, time_limit=time_limit)
    if certified.chain is not None:
        fast = ao.RefineOptions(topology_steps=())
        runs["fixed-assignment"] = lambda: ao.solve(scn, warm_start=ao.ChainStart(certified.chain),
                                                    time_limit=time_limit, options=fast)
    for key, run in runs.items():
        if not table.has(map=name, start=key):
            record(key, run(), opt_bps)


def _median(values):
    values = [float(v) for v in values if v not in ("", None)]
    return statistics.median(values) if values else float("nan")


def _summary(rows: list[dict]) -> list[dict]:
    out = []
    for start in dict.fromkeys(r["start"] for r in rows):
        mine = [r for r in rows if r["start"] == start]
        gaps = [float(r["gap_pct"]) for r in mine if r["gap_pct"] != ""]
        out.append({
            "start": start,
            "feasible": f"{sum(r['feasible'] == 'True' for r in mine)}/{len(mine)}",
            "time_median": _median(r["time_s"] for r in mine),
            "iterations_median": _median(r["nlp_iterations"] for r in mine),
            "mi_time_median": _median(r["mi_time_s"] for r in mine),
            "mi_nodes_median": _median(r["mi_nodes"] for r in mine),
            "c_bot_median": _median(r["c_bot_mbps"] for r in mine),
            "gap_median": statistics.median(gaps) if gaps else float("nan"),
            "gap_max": max(gaps) if gaps else float("nan"),
            "within_1pct": f"{sum(g <= 1.0 for g in gaps)}/{len(gaps)}",
        })
    return out


def _write_summary(path: Path, summary: list[dict]) -> None:
    keys = list(summary[0]) if summary else ["start"]
    lines = [",".join(keys)] + [",".join(f"{s[k]:.4f}" if isinstance(s[k], float) else str(s[k]) for k in keys)
                                for s in summary]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _plot(summary: list[dict], rows: list[dict], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax_t, ax_g = fig.subplots(1, 2)
    starts = [s["start"] for s in summary]
    y = np.arange(len(starts))
    for k, start in enumerate(starts):
        times = [float(r["time_s"]) for r in rows if r["start"] == start]
        gaps = [float(r["gap_pct"]) for r in rows if r["start"] == start and r["gap_pct"] != ""]
        ax_t.scatter(times, np.full(len(times), k), s=14, alpha=0.7)
        ax_g.scatter(gaps, np.full(len(gaps), k), s=14, alpha=0.7)
    ax_t.scatter([s["time_median"] for s in summary], y, marker="|", s=300, color="black", label="median")
    ax_t.set_xscale("log")
    ax_t.set_yticks(y, starts)
    ax_t.set_xlabel("time per map [s] (log)")
    ax_t.legend(loc="upper right")
    ax_g.axvline(1.0, color="grey", ls="--", lw=1)
    ax_g.set_xscale("symlog", linthresh=0.01)             # small gaps and 100 % (infeasible) both visible
    ax_g.set_xlim(-0.002, 150)
    ax_g.set_yticks(y, [""] * len(starts))
    ax_g.set_xlabel("bottleneck gap to certified optimum [%] (100 = infeasible)")
    fig.suptitle("Refinement from different starts")
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    raise SystemExit(main())
