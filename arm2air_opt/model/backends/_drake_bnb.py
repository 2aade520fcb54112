"""``drake-bnb``: Drake ``MathematicalProgram`` solved by ``MixedIntegerBranchAndBound`` with
Clarabel for the relaxations. Exact but slow; it has no time limit of its own, so its child
process is stopped at the limit."""

from __future__ import annotations

import numpy as np

from ...scene._result import Status
from ._child import ChildBackend, mip_from_payload, task_options
from ._solution import CorridorSolution, decoded_solution, no_solution

__all__ = ["DRAKE_BNB", "drake_bnb_task", "finish_drake_bnb"]


def drake_bnb_task(p: dict, time_left: float, folder: str) -> dict:
    """In the child, which is killed at the limit: B&B has no time limit of its own."""
    import logging

    from pydrake.solvers import ClarabelSolver, MathematicalProgram, MixedIntegerBranchAndBound, SolutionResult

    if not task_options(p).get("verbose", False):
        logging.getLogger("drake").setLevel(logging.WARNING)
    mip = mip_from_payload(p)
    prog = MathematicalProgram()
    cont = prog.NewContinuousVariables(int((~mip.integer).sum()), "z")
    bins = prog.NewBinaryVariables(int(mip.integer.sum()), "y")
    z = np.empty(mip.n_vars, dtype=object)
    z[~mip.integer] = cont
    z[mip.integer] = bins
    prog.AddBoundingBoxConstraint(mip.lb[~mip.integer], mip.ub[~mip.integer], cont)
    prog.AddLinearConstraint(mip.M.toarray(), mip.row_lo, mip.row_hi, z)
    for G, h, t in mip.cones:
        cols = np.unique(np.concatenate([G.indices, [t]]))
        A = np.zeros((1 + G.shape[0], len(cols)))
        A[0, np.searchsorted(cols, t)] = 1.0
        A[1:] = G[:, cols].toarray()
        prog.AddLorentzConeConstraint(A, np.concatenate([[0.0], h]), z[cols])
    nz = np.flatnonzero(mip.c)
    prog.AddLinearCost(mip.c[nz], 0.0, z[nz])
    bnb = MixedIntegerBranchAndBound(prog, ClarabelSolver().solver_id())
    code = bnb.Solve()
    if code == SolutionResult.kSolutionFound:
        return {"code": "ok", "z": np.array([bnb.GetSolution(v) for v in z]), "cost": float(bnb.GetOptimalCost())}
    return {"code": str(code)}


def finish_drake_bnb(problem, mip, r: dict, start) -> CorridorSolution:
    code = r["code"]
    if code != "ok":
        status = Status.INFEASIBLE if "Infeasible" in code else Status.FAILED
        return no_solution("drake-bnb", mip.form, status, start, f"MixedIntegerBranchAndBound: {code}")
    # Branch and bound to completion proves optimality: the bound is the optimum itself.
    return decoded_solution(problem, mip, "drake-bnb", Status.OPTIMAL, r["z"], r["cost"], None, start,
                            "MixedIntegerBranchAndBound solved to optimality")


DRAKE_BNB = ChildBackend("drake-bnb", "pydrake", f"{__name__}:drake_bnb_task", finish_drake_bnb, own_time_limit=False)
