"""IMPC-MD on the 9 planning-test maps and the first 10 comm-holdout maps.

    python -m studies.bench_impc_md [--quick] [--time-limit 60]

Per split it prints two rows. ``own`` is IMPC-MD's Result, its own settled formation.
``polished`` is that formation after the framework's refinement NLP, recorded by the
method in ``solver.method_stats["polished"]``. Each row gives the median runtime (``own``: up to the
verified formation; ``polished``: the whole call), the feasible count, the median and mean
bottleneck in Mbit/s (an infeasible chain counts 0, as in the paper), the mean capacity
variance, the mean D_max, the mean hop-distance variance and Move (the mean relay
displacement from the aligned source chain, ``arm2air_learn.default_aligned_start()``).
Then the median topology edges, median MPC steps, settled count and median per-step time.
``--quick``: two maps per split. Threads are pinned to one (set before numpy loads).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import arm2air_opt as ao  # noqa: E402


def _maps(quick: bool) -> list[tuple[str, list[ao.Scenario]]]:
    k = 2 if quick else None
    return [("planning-test", ao.split_scenarios("planning-test")[:k or 9]),
            ("comm-holdout", ao.split_scenarios("comm-holdout")[:k or 10])]


def _row(scn: ao.Scenario, relays: np.ndarray, prior: np.ndarray, runtime: float) -> dict:
    m = ao.evaluate(scn, relays)
    return {"t": runtime, "feasible": m.feasible, "c_eff": m.c_eff_bps / 1e6, "var_c": m.capacity_var_bps2 / 1e12,
            "d_max": m.d_max_m, "var_d": m.hop_dist_var_m2,
            "move": float(np.linalg.norm(relays - prior, axis=1).mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_impc_md", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="two maps per split")
    p.add_argument("--time-limit", type=float, default=60.0)
    args = p.parse_args(argv)

    import arm2air_learn as al  # the aligned source chain, for Move only

    aligned_start = al.default_aligned_start()
    print(f"impc-md, time limit {args.time_limit:g} s, rng 0; host {platform.machine()}, {os.cpu_count()} cores, "
          f"OMP_NUM_THREADS={os.environ['OMP_NUM_THREADS']}")
    print("bottleneck in Mbit/s (infeasible = 0); varC in (Mbit/s)^2; Move from the aligned source chain")
    header = (f"{'split':>13} {'variant':>8} {'maps':>4} {'t_med s':>7} {'feas':>4} {'Cbot_med':>8} {'Cbot_mean':>9} "
              f"{'varC':>7} {'Dmax m':>6} {'varD m2':>7} {'Move m':>6} {'edges':>5} {'steps':>5} {'settled':>7} "
              f"{'step ms':>7}")
    print(header)
    for split, scenarios in _maps(args.quick):
        own, polished, info = [], [], []
        for scn in scenarios:
            prior = aligned_start.propose(scn)
            t0 = time.perf_counter()
            res = ao.solve(scn, method="impc-md", time_limit=args.time_limit, rng=0)
            wall = time.perf_counter() - t0
            sv = res.solver.method_stats
            relays = res.chain[1:-1] if res.chain is not None else None
            if relays is None:                          # no chain at all: infeasible, nothing to measure
                own.append({"t": sv.get("formation_time_s", wall), "feasible": False, "c_eff": 0.0, "var_c": np.nan,
                            "d_max": np.nan, "var_d": np.nan, "move": np.nan})
                polished.append({**own[-1], "t": wall})
            else:
                own.append(_row(scn, relays, prior, sv.get("formation_time_s", wall)))
                pol = sv.get("polished")
                polished.append(_row(scn, np.array(pol["relays"]), prior, wall) if pol else
                                {**own[-1], "t": wall})
            info.append({"edges": sv.get("topology_edges", np.nan), "steps": sv.get("mpc_steps", 0),
                         "settled": bool(sv.get("settled", False)),
                         "step_ms": 1e3 * float(np.mean(sv["mpc_step_s"])) if sv.get("mpc_step_s") else np.nan})
            print(f"  {split} seed {scn.provenance.seed}: {res.status.value}, {wall:.1f} s, "
                  f"C_bot {own[-1]['c_eff']:.3f} (polished {polished[-1]['c_eff']:.3f}) Mbit/s, "
                  f"{info[-1]['edges']} edges, {info[-1]['steps']} steps", flush=True)
        extra = {k: [r[k] for r in info] for k in info[0]}
        for name, rows in (("own", own), ("polished", polished)):
            col = {k: np.array([r[k] for r in rows], dtype=float) for k in rows[0]}
            print(f"{split:>13} {name:>8} {len(rows):>4} {np.median(col['t']):7.2f} {int(col['feasible'].sum()):>4} "
                  f"{np.median(col['c_eff']):8.3f} {np.mean(col['c_eff']):9.3f} {np.nanmean(col['var_c']):7.3f} "
                  f"{np.nanmean(col['d_max']):6.2f} {np.nanmean(col['var_d']):7.3f} {np.nanmean(col['move']):6.2f} "
                  f"{np.nanmedian(extra['edges']):5.0f} {statistics.median(extra['steps']):5.0f} "
                  f"{sum(extra['settled']):>7} {np.nanmedian(extra['step_ms']):7.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
