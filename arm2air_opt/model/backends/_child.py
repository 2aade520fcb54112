"""The exact backends run in a child process (``model._isolate``): a crash in a native solver
library becomes ``failed`` with the signal named, a hang past the time limit (plus
``GRACE_S`` and 5 % of the limit) ``timeout``; the caller lives on. The child gets the model
as flat arrays and returns the raw solution; decoding and status mapping happen here."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from ...scene._result import Status
from .._conic_mip import ConicMIP
from .._corridor_model import CorridorProblem
from .._isolate import run_in_child
from ._solution import CorridorSolution, no_solution

__all__ = ["GRACE_S", "ChildBackend", "mip_from_payload", "solve_in_child", "task_options"]

# A child that outlives its own time limit by this (+ 5 % of the limit) is killed.
GRACE_S = 1.0


@dataclass(frozen=True)
class ChildBackend:
    """An exact backend, run in a child process: ``task`` ("module:function") builds and
    solves the model there from its arrays; ``finish`` decodes the raw answer here."""

    name: str
    solver_module: str      # the solver's package, checked importable before the child starts
    task: str
    finish: Callable[[CorridorProblem, ConicMIP, dict, float], CorridorSolution]
    own_time_limit: bool = True     # False: the solver has none, the child is stopped at the limit


def solve_in_child(problem: CorridorProblem, mip: ConicMIP, spec: ChildBackend, time_limit: float, options: dict,
                   start: float) -> CorridorSolution:
    backend = spec.name
    if importlib.util.find_spec(spec.solver_module) is None:   # here: the child could import what this process hides
        raise ImportError(f"No module named {spec.solver_module!r}")
    payload = {**_mip_payload(mip), "gateway": problem.gateway, "target": problem.target,
               "n_hops": problem.n_hops, **_options_payload(options)}
    grace = GRACE_S + 0.05 * time_limit if spec.own_time_limit else 0.0
    out = run_in_child(spec.task, payload, deadline=start + time_limit, grace_s=grace)
    if options.get("verbose") and out.log:
        sys.stderr.write(out.log)
    if out.kind == "ok":
        sol = spec.finish(problem, mip, out.result, start)
        return replace(sol, stats={**sol.stats, "isolation_overhead_s": out.overhead_s})
    if out.kind == "error":
        unavailable = out.error_type in ("ImportError", "ModuleNotFoundError")
        return no_solution(backend, mip.form, Status.FAILED, start,
                           f"backend unavailable: {out.message}" if unavailable else out.message)
    if out.kind == "timeout":
        return no_solution(backend, mip.form, Status.TIMEOUT, start,
                           f"{backend} did not finish within its {time_limit:g} s limit: {out.message}")
    return no_solution(backend, mip.form, Status.FAILED, start, f"{backend} crashed: {out.message}",
                       signal=out.signal)


def _mip_payload(mip: ConicMIP) -> dict:
    """The model as flat arrays (see ``mip_from_payload``); the cones' G stacked row-wise."""
    G = sp.vstack([g for g, _, _ in mip.cones], format="csr") if mip.cones else sp.csr_matrix((0, mip.n_vars))
    return {
        "c": mip.c, "M_data": mip.M.data, "M_indices": mip.M.indices, "M_indptr": mip.M.indptr,
        "M_shape": np.array(mip.M.shape), "row_lo": mip.row_lo, "row_hi": mip.row_hi, "lb": mip.lb, "ub": mip.ub,
        "integer": mip.integer, "G_data": G.data, "G_indices": G.indices, "G_indptr": G.indptr,
        "cone_rows": np.array([g.shape[0] for g, _, _ in mip.cones], dtype=np.int64),
        "cone_h": np.concatenate([np.asarray(h, float) for _, h, _ in mip.cones]) if mip.cones else np.zeros(0),
        "cone_t": np.array([t for _, _, t in mip.cones], dtype=np.int64),
        "x_index": mip.x_index, "d_index": int(mip.d_index), "y_pairs": mip.y_pairs, "y_index": mip.y_index,
        "form": mip.form, "info": mip.info,
    }


def mip_from_payload(p: dict) -> ConicMIP:
    n = int(p["c"].size)
    M = sp.csr_matrix((p["M_data"], p["M_indices"], p["M_indptr"]), shape=tuple(int(v) for v in p["M_shape"]))
    G = sp.csr_matrix((p["G_data"], p["G_indices"], p["G_indptr"]), shape=(int(p["cone_rows"].sum()), n))
    ends = np.concatenate([[0], np.cumsum(p["cone_rows"])]).astype(int)
    cones = tuple((G[a:b], p["cone_h"][a:b], int(t)) for a, b, t in zip(ends[:-1], ends[1:], p["cone_t"]))
    return ConicMIP(c=p["c"], M=M, row_lo=p["row_lo"], row_hi=p["row_hi"], lb=p["lb"], ub=p["ub"],
                    integer=p["integer"].astype(bool), cones=cones, x_index=p["x_index"], d_index=int(p["d_index"]),
                    y_pairs=p["y_pairs"], y_index=p["y_index"], form=p["form"], info=dict(p["info"]))


def _options_payload(options: dict) -> dict:
    plain = {k: v for k, v in options.items() if k != "warm_z"}
    extra = {"warm_z": np.asarray(options["warm_z"], dtype=float)} if "warm_z" in options else {}
    return {"options": plain, **extra}


def task_options(p: dict) -> dict:
    options = dict(p["options"])
    if "warm_z" in p:
        options["warm_z"] = p["warm_z"]
    return options

