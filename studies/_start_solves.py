"""The solves of ``studies.bench_start``: one map from every start, then ``micp``, each on a
fresh copy of the map, timed in wall and CPU time, and the map's reference and winner."""

from __future__ import annotations

import time

import numpy as np

import arm2air_opt as ao

from ._start_metrics import fresh_copy, tree_cpu_s

__all__ = ["START_NAMES", "TIE", "load_starts", "solve_map", "warm_up"]

START_NAMES = ("learned", "straight", "coarse", "aligned")
LEARNED_NAME = "transformer"        # TransformerWarmStart.name: what the default start must be
TIE = 1e-3                          # bottlenecks this close (relative) are one chain's worth


def load_starts() -> tuple[dict, object | None]:
    """Start name -> ``solve``'s ``warm_start`` (None for ``learned``: the default start, as a
    user meets it), and the learned provider (for the model's own metrics; None without torch)."""
    import arm2air_learn as al

    starts = {"learned": None, "straight": ao.StraightLineStart(), "coarse": ao.CoarseChainStart(),
              "aligned": al.default_aligned_start()}
    try:
        provider = al.default_learned_start()
    except ImportError as exc:
        print(f"note: the learned start is unavailable ({exc}); its rows use solve()'s fallback")
        provider = None
    return starts, provider


def _timed(scn: ao.Scenario, time_limit: float, **kwargs) -> tuple[ao.Result, float, float]:
    scn = fresh_copy(scn)               # built before the clocks start: the copy is not the solve's work
    t0, c0 = time.perf_counter(), tree_cpu_s()
    res = ao.solve(scn, time_limit=time_limit, **kwargs)
    return res, time.perf_counter() - t0, tree_cpu_s() - c0


def warm_up(scn: ao.Scenario, starts: dict, time_limit: float, micp: bool) -> None:
    """Untimed solves of ``scn`` from every start (and one ``micp`` if asked): the model, the
    library, the NLP of this relay count and the helper process are loaded before any timing."""
    for start in starts.values():
        _timed(scn, time_limit, warm_start=start)
    if micp:
        _timed(scn, min(time_limit, 10.0), method="micp")


def _record(res: ao.Result, wall: float, cpu: float) -> dict:
    rec = res.solver
    return {"status": res.status.value, "feasible": bool(res.feasible),
            "c_bot_bps": float(res.metrics.c_eff_bps) if res.feasible else 0.0,
            "wall_s": wall, "cpu_s": cpu, "topology_search": bool(rec.topology_search),
            "winner_label": None if rec.winner is None else str(rec.winner),
            "warm_start": rec.warm_start, "fallback": rec.warm_start_fallback,
            "certified": bool(rec.certified),
            "chain": None if res.chain is None or not res.feasible else np.asarray(res.chain).tolist()}


def solve_map(scn: ao.Scenario, starts: dict, order, time_limit: float) -> dict:
    """Solve ``scn`` from each start in ``order``, then ``micp``; the reference (the best
    verified chain of them all, ``certified`` where ``micp`` says optimal), each run's quality
    against it and the map's winner among the starts (best bottleneck, ties within ``TIE`` to
    the less CPU time)."""
    runs = {}
    for name in order:
        res, wall, cpu = _timed(scn, time_limit, warm_start=starts[name])
        runs[name] = _record(res, wall, cpu)
        if name == "learned" and runs[name]["warm_start"] != LEARNED_NAME:
            print(f"warning: the default start was {runs[name]['warm_start']!r} "
                  f"({runs[name]['fallback']}), not the learned one", flush=True)
    res, wall, cpu = _timed(scn, time_limit, method="micp")
    micp = _record(res, wall, cpu)
    every = {**runs, "micp": micp}
    best_by = max(every, key=lambda k: every[k]["c_bot_bps"])
    best = every[best_by]["c_bot_bps"]
    for run in every.values():
        run["quality"] = run["c_bot_bps"] / best if best > 0 else None
    feasible = [k for k in order if runs[k]["feasible"]]
    winner = "none"
    if feasible:
        top = max(runs[k]["c_bot_bps"] for k in feasible)
        tied = [k for k in feasible if runs[k]["c_bot_bps"] >= (1 - TIE) * top]
        winner = min(tied, key=lambda k: runs[k]["cpu_s"])
    return {"order": list(order), "starts": runs, "micp": micp,
            "best_bps": best, "best_by": best_by if best > 0 else None,
            "best_chain": every[best_by]["chain"] if best > 0 else None,
            "certified": micp["status"] == ao.Status.OPTIMAL.value, "winner": winner}
