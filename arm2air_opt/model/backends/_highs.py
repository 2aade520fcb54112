"""``highs`` (highspy): a MILP. Each cone becomes polyhedral outer cuts, refined by an
outer-approximation loop (cuts along the hop directions of each incumbent) until the true
longest hop of the incumbent is within ``oa_rtol`` of the MILP's bound; the MILP optimum is a
valid lower bound, the incumbent's longest hop an upper bound."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ...scene._result import Status
from ._child import ChildBackend, mip_from_payload, task_options
from ._solution import CorridorSolution, decoded_solution, no_solution

__all__ = ["HIGHS", "finish_highs", "highs_task"]

_HIGHS_STATUS = {"kOptimal": Status.OPTIMAL, "kInfeasible": Status.INFEASIBLE, "kTimeLimit": Status.TIMEOUT,
                 "kIterationLimit": Status.TIMEOUT, "kSolutionLimit": Status.TIMEOUT}


def _initial_directions() -> np.ndarray:
    """Unit vectors: 16 azimuths at elevations 0, +-30 deg, 8 at +-60 deg, and the poles."""
    dirs = []
    for elev, count in ((0.0, 16), (30.0, 16), (-30.0, 16), (60.0, 8), (-60.0, 8)):
        az = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
        e = np.radians(elev)
        dirs.append(np.stack([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(count, np.sin(e))], axis=1))
    dirs.append(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]))
    return np.vstack(dirs)


def highs_task(p: dict, time_left: float, folder: str) -> dict:
    """In the child: the outer-approximation loop; returns the last MILP's solution."""
    import highspy

    start = time.perf_counter()
    options = task_options(p)
    mip = mip_from_payload(p)
    n_hops, gateway, target = int(p["n_hops"]), p["gateway"], p["target"]
    rtol = float(options.get("oa_rtol", 1e-3))
    max_rounds = int(options.get("oa_rounds", 20))
    h = highspy.Highs()
    h.silent()
    h.setOptionValue("output_flag", bool(options.get("verbose", False)))
    h.setOptionValue("threads", 1)
    h.setOptionValue("mip_rel_gap", float(options.get("mip_rel_gap", 1e-6)))
    h.setOptionValue("random_seed", int(options.get("seed", 0)))
    # Root work that does not pay on these small corridor MILPs (the same optima in less time
    # without it): lifting in probing, the analytic centre and the feasibility-jump heuristic.
    h.setOptionValue("mip_lifting_for_probing", 0)
    h.setOptionValue("mip_find_analytic_centre", False)
    h.setOptionValue("mip_heuristic_run_feasibility_jump", False)
    inf = highspy.kHighsInf
    n = mip.n_vars
    h.addVars(n, np.where(np.isinf(mip.lb), -inf, mip.lb), np.where(np.isinf(mip.ub), inf, mip.ub))
    h.changeColsCost(n, np.arange(n, dtype=np.int32), mip.c)
    ints = np.flatnonzero(mip.integer).astype(np.int32)
    h.changeColsIntegrality(len(ints), ints, np.full(len(ints), highspy.HighsVarType.kInteger))
    M = mip.M
    h.addRows(M.shape[0], np.where(np.isinf(mip.row_lo), -inf, mip.row_lo),
              np.where(np.isinf(mip.row_hi), inf, mip.row_hi), M.nnz,
              M.indptr.astype(np.int32), M.indices.astype(np.int32), M.data)

    def add_cuts(directions_per_cone):
        # u . (G z + h) - z[t] <= 0 for each direction u of each cone.
        for (G, off, t), dirs in zip(mip.cones, directions_per_cone):
            cols = np.unique(G.indices)                       # the few variables the cone reads
            Gc = G[:, cols].toarray()                         # (3, len(cols))
            idx = np.concatenate([cols, [t]]).astype(np.int32)
            for u in dirs:
                val = np.concatenate([u @ Gc, [-1.0]])
                keep = val != 0.0                             # no explicit zeros in the matrix
                h.addRow(-inf, float(-u @ off), int(keep.sum()), idx[keep], val[keep])

    add_cuts([_initial_directions()] * len(mip.cones))
    rounds, nodes, bound, z, code = 0, 0, None, None, "kNotset"
    while True:
        left = time_left - (time.perf_counter() - start)
        if left <= 0:
            code = "kTimeLimit"
            break
        h.setOptionValue("time_limit", float(left))
        h.run()
        rounds += 1
        code = h.modelStatusToString(h.getModelStatus()).replace(" ", "")
        code = {"Optimal": "kOptimal", "Infeasible": "kInfeasible", "Timelimitreached": "kTimeLimit"}.get(code, code)
        info = h.getInfo()
        nodes += int(info.mip_node_count)
        if code != "kOptimal":
            if code == "kTimeLimit" and info.primal_solution_status > 0:
                z = np.array(h.getSolution().col_value)
                bound = float(info.mip_dual_bound)
            break
        z = np.array(h.getSolution().col_value)
        bound = float(info.mip_dual_bound)                # bound of the outer MILP: a lower bound on D*
        relays, _ = mip.decode(z, n_hops)
        chain = np.vstack([gateway, relays, target])
        hops = np.diff(chain, axis=0)
        lengths = np.linalg.norm(hops, axis=1)
        if lengths.max() <= bound * (1 + rtol) + 1e-9 or rounds >= max_rounds:
            break
        # Cut off the incumbent: one cut per hop along its own direction.
        dirs = hops / np.maximum(lengths, 1e-12)[:, None]
        add_cuts([d[None] for d in dirs])
    out = {"code": code, "bound": bound, "nodes": nodes, "rounds": rounds, "rtol": rtol}
    if z is not None:
        out["z"] = z
    return out


def finish_highs(problem, mip, r: dict, start) -> CorridorSolution:
    code, rounds = r["code"], r["rounds"]
    status = _HIGHS_STATUS.get(code, Status.FAILED)
    if "z" not in r:
        return no_solution("highs", mip.form, status, start, f"HiGHS status {code}, no solution",
                           bound=r["bound"], nodes=r["nodes"], oa_rounds=rounds)
    sol = decoded_solution(problem, mip, "highs", status, r["z"], r["bound"], r["nodes"], start, f"HiGHS status {code}",
                           highs_status=code, oa_rounds=rounds)
    if status is Status.OPTIMAL and sol.gap is not None and sol.gap > r["rtol"]:
        # Out of refinement rounds: optimal for the polyhedral model only.
        sol = replace(sol, status=Status.FEASIBLE,
                      message=sol.message + f"; outer approximation gap {sol.gap:.2e} after {rounds} rounds")
    return sol


HIGHS = ChildBackend("highs", "highspy", f"{__name__}:highs_task", finish_highs)
