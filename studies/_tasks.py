"""Task functions that studies share, run inside a worker: ``solve_task`` runs one
``ao.solve`` call from plain data and returns its Result with the numbers studies tabulate.

Options of a solve task (all JSON data; every one shapes the row and so its key):

- ``method``, ``backend``, ``time_limit``, ``method_options``: as ``ao.solve`` takes them;
- ``start``: the warm start, built in the worker: ``None`` (``solve``'s default), ``straight``,
  ``coarse``, ``chain`` (the task's ``data["chain"]``), ``aligned`` or ``learned`` (the
  learned side's shipped starts, loaded once per worker);
- ``prior`` (data): the structural prior X0 of the movement term, the task's
  ``data["prior"]`` ((N, 3) relays or the (N+2, 3) chain as nested lists), passed to ``solve``
  as ``prior`` (absent or ``None``: ``solve``'s default, the warm start); being data, it is
  part of the task's key;
- ``refine``: ``ao.RefineOptions`` as :func:`refine_options_to_dict` writes it;
- ``prebuild``: build the map's free-space corridors, its corridor model and the NLP of its
  size before the timed solve (passed to ``solve``), so that the time of every row leaves out
  this one-off per-map work alike (``prebuild_s`` reports it);
- ``warm_up``: before the first task of a worker, solve a small open field once (``micp``
  with SCIP, then the NLP), so that no row's time holds the worker's one-off start costs
  (loading IPOPT, starting the exact backends' child process).

The task's ``seed`` is ``solve``'s ``rng``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time

import numpy as np

import arm2air_opt as ao

__all__ = ["START_KINDS", "refine_options_from_dict", "refine_options_to_dict", "result_summary", "solve_task"]

START_KINDS = (None, "straight", "coarse", "chain", "aligned", "learned")


def refine_options_to_dict(options: ao.RefineOptions | None = None) -> dict:
    """Every field of ``options`` (default: the defaults) as JSON data."""
    return dataclasses.asdict(options or ao.RefineOptions())


def refine_options_from_dict(data: dict | None) -> ao.RefineOptions:
    """The ``ao.RefineOptions`` of :func:`refine_options_to_dict`'s dictionary (or a part of it)."""
    data = dict(data or {})
    if "weights" in data:
        data["weights"] = ao.NLPWeights(**data["weights"])
    if "topology_steps" in data:
        data["topology_steps"] = tuple(tuple(int(v) for v in step) for step in data["topology_steps"])
    return ao.RefineOptions(**data)


@functools.lru_cache(maxsize=None)
def _learned_start(kind: str):
    import arm2air_learn as al

    return al.default_aligned_start() if kind == "aligned" else al.default_learned_start()


def _start(kind, data: dict):
    if kind not in START_KINDS:
        raise ValueError(f"start: {kind!r} is not one of {list(START_KINDS)}")
    if kind is None:
        return None
    if kind == "straight":
        return ao.StraightLineStart()
    if kind == "coarse":
        return ao.CoarseChainStart()
    if kind == "chain":
        return ao.ChainStart(np.asarray(data["chain"], dtype=float))
    return _learned_start(kind)


@functools.lru_cache(maxsize=None)
def _warm_up() -> None:
    field = ao.Scenario(gateway=[10.0, 30.0, 3.0], target=[40.0, 30.0, 3.0], buildings=(),
                        workspace=ao.Workspace([0.0, 0.0, 0.0], [60.0, 60.0, 12.0], 2.0, 8.0),
                        relays=3, r_max=13.5, d_safe=1.5, channel=ao.ChannelModel.paper(13.5))
    ao.solve(field, method="micp", backend="scip", time_limit=30.0)


def _number(value) -> float | None:
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else float(value)


def result_summary(res: ao.Result) -> dict:
    """The numbers a study tabulates from one Result (SI, with Mbit/s and ms for rates and
    delays), plus the Result itself as JSON data under ``result``."""
    m = res.metrics
    rec = res.solver
    mi = rec.mi or []
    return {
        "status": res.status.value,
        "feasible": res.feasible,
        "time_s": _number(res.timings_s.get("total")),
        "nlp_iterations": int(rec.nlp_iterations or 0),
        "mi_time_s": float(sum(s.get("time_s") or 0.0 for s in mi)) if mi else None,
        "mi_nodes": int(sum(s.get("nodes") or 0 for s in mi)) if mi else None,
        "topology_search": bool(rec.topology_search),
        "certified": bool(rec.certified),
        "mi_longest_hop_m": _number(rec.mi_longest_hop_m),
        "c_bot_mbps": None if m is None else m.c_bot_bps / 1e6,
        "c_eff_mbps": 0.0 if m is None else m.c_eff_bps / 1e6,
        "delay_ms": None if m is None else m.delay_s * 1e3,
        "length_m": None if m is None else m.length_m,
        "d_max_m": None if m is None else m.d_max_m,
        "move_m": None if m is None else _number(m.move_m),
        "capacity_var_mbps2": None if m is None else m.capacity_var_bps2 / 1e12,
        "hop_dist_var_m2": None if m is None else m.hop_dist_var_m2,
        "message": res.message,
        "result": res.to_dict(),
    }


def solve_task(task: dict) -> dict:
    """One ``ao.solve`` call of a task dictionary (see the module's doc)."""
    opts, data = task["options"], task["data"]
    if opts.get("warm_up"):
        _warm_up()
    scn = ao.scenario_from_dict(data["scenario"])
    refine = refine_options_from_dict(opts.get("refine"))
    kwargs = {}
    if data.get("prior") is not None:
        kwargs["prior"] = np.asarray(data["prior"], dtype=float)
    start = _start(opts.get("start"), data)
    if start is not None:
        kwargs["warm_start"] = start
    prebuild_s = None
    if opts.get("prebuild"):
        t0 = time.perf_counter()
        kwargs["corridors"] = ao.free_space_corridors(scn, method=refine.corridor_method)
        with ao.borrow_refinement_nlp(scn.relays, ao.build_corridor_problem(scn, kwargs["corridors"]).A.shape[1]):
            pass                                # built, and left idle for the solve to borrow
        prebuild_s = time.perf_counter() - t0
    res = ao.solve(scn, method=opts.get("method", "arm2air"), backend=opts.get("backend"),
                   time_limit=float(opts.get("time_limit", 30.0)), options=refine, rng=int(task.get("seed", 0)),
                   method_options=opts.get("method_options"), **kwargs)
    return result_summary(res) | {"prebuild_s": prebuild_s}
