"""``scip`` (pyscipopt): the ``ConicMIP`` with its cones as convex quadratic constraints;
spatial branch-and-bound, exact to SCIP's tolerances. The default certifying backend.

The SCIP wheel bundles IPOPT with MUMPS and METIS 5, and that METIS writes past a heap
block (valgrind: in ``libmetis__CreateCoarseGraph``); glibc then aborts at a later ``free``.
MUMPS picks METIS for the larger systems that SCIP's NLP heuristics hand to IPOPT (maps of
about 10 relays or more), so SCIP's IPOPT orders with AMD here (``mumps_pivot_order 0``
through ``nlpi/ipopt/optfile``), which never calls METIS.
"""

from __future__ import annotations

import os

import numpy as np

from ...scene._result import Status
from ._child import ChildBackend, mip_from_payload, task_options
from ._solution import CorridorSolution, decoded_solution, no_solution

__all__ = ["SCIP", "finish_scip", "scip_task"]

# IPOPT inside SCIP: order with AMD, never with the bundled METIS (see the module docstring).
_SCIP_IPOPT_OPTIONS = "mumps_pivot_order 0\n"

_SCIP_STATUS = {
    "optimal": Status.OPTIMAL, "gaplimit": Status.OPTIMAL, "infeasible": Status.INFEASIBLE,
    "timelimit": Status.TIMEOUT, "nodelimit": Status.TIMEOUT, "memlimit": Status.FAILED,
    "userinterrupt": Status.FAILED, "unbounded": Status.FAILED, "inforunbd": Status.FAILED,
}


def scip_task(p: dict, time_left: float, folder: str) -> dict:
    """In the child: the ``ConicMIP`` with its cones as convex quadratic constraints."""
    from pyscipopt import Model, quicksum

    options = task_options(p)
    mip = mip_from_payload(p)
    ipopt_options = os.path.join(folder, "ipopt.opt")
    with open(ipopt_options, "w") as f:
        f.write(_SCIP_IPOPT_OPTIONS)
    model = Model("corridor")
    model.hideOutput(not options.get("verbose", False))
    model.setParam("limits/time", float(time_left))
    model.setParam("randomization/randomseedshift", int(options.get("seed", 0)))
    model.setParam("nlpi/ipopt/optfile", ipopt_options)
    for key, value in options.get("params", {}).items():
        model.setParam(key, value)
    z = [
        model.addVar(lb=None if np.isinf(lo) else float(lo), ub=None if np.isinf(hi) else float(hi),
                     vtype="B" if is_int else "C", name=f"z{j}")
        for j, (lo, hi, is_int) in enumerate(zip(mip.lb.tolist(), mip.ub.tolist(), mip.integer.tolist()))
    ]

    def linear(A, r):
        lo, hi = A.indptr[r], A.indptr[r + 1]
        return quicksum(v * z[j] for j, v in zip(A.indices[lo:hi].tolist(), A.data[lo:hi].tolist()))

    for r in range(mip.n_rows):
        expr, lo, hi = linear(mip.M, r), float(mip.row_lo[r]), float(mip.row_hi[r])
        if lo == hi:
            model.addCons(expr == lo)
        else:
            if np.isfinite(lo):
                model.addCons(expr >= lo)
            if np.isfinite(hi):
                model.addCons(expr <= hi)
    for G, h, t in mip.cones:
        terms = [linear(G, k) + float(h[k]) for k in range(G.shape[0])]
        model.addCons(quicksum(e * e for e in terms) <= z[t] * z[t])
    model.setObjective(quicksum(float(cj) * z[j] for j, cj in enumerate(mip.c.tolist()) if cj), "minimize")
    if "warm_z" in options:
        sol = model.createPartialSol()
        for j, value in enumerate(options["warm_z"].tolist()):
            model.setSolVal(sol, z[j], value)
        model.addSol(sol)
    model.optimize()
    code = model.getStatus()
    out = {"code": code, "bound": float(model.getDualbound()) if code != "infeasible" else None,
           "nodes": int(model.getNNodes()), "solving_time_s": float(model.getSolvingTime())}
    if model.getNSols() > 0:
        best = model.getBestSol()
        out["z"] = np.array([model.getSolVal(best, v) for v in z])
    return out


def finish_scip(problem, mip, r: dict, start) -> CorridorSolution:
    code = r["code"]
    status = _SCIP_STATUS.get(code, Status.FAILED)
    if "z" not in r:
        return no_solution("scip", mip.form, status, start, f"SCIP status {code!r}, no solution",
                           bound=r["bound"], nodes=r["nodes"])
    return decoded_solution(problem, mip, "scip", status, r["z"], r["bound"], r["nodes"], start,
                            f"SCIP status {code!r}",
                            scip_status=code, solving_time_s=r["solving_time_s"])


SCIP = ChildBackend("scip", "pyscipopt", f"{__name__}:scip_task", finish_scip)
