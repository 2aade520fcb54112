"""Backends for the mixed-integer corridor model.

Every backend takes the same model and returns a ``CorridorSolution``; each maps its own
status codes onto ``Status`` in one table. A backend that fails, times out or cannot be
imported gives a status and a message, never an exception.

- ``scip`` (pyscipopt): the ``ConicMIP`` with its cones as convex quadratic constraints;
  spatial branch-and-bound, exact to SCIP's tolerances. The default certifying backend.
- ``highs`` (highspy): a MILP. Each cone becomes polyhedral outer cuts, refined by an
  outer-approximation loop (cuts along the hop directions of each incumbent) until the
  true longest hop of the incumbent is within ``oa_rtol`` of the MILP's bound; the MILP
  optimum is a valid lower bound, the incumbent's longest hop an upper bound.
- ``drake-bnb``: Drake ``MathematicalProgram`` solved by ``MixedIntegerBranchAndBound``
  with Clarabel for the relaxations. Exact but slow; it has no time limit of its own, so
  its child process is stopped at the limit.
- ``gcs``: Drake ``GraphOfConvexSets`` over the layered graph (vertex = hop h in region r);
  the convex relaxation gives a lower bound, sampled paths are solved as convex
  restrictions and the best one is kept. Not a certificate unless the gap closes. Clarabel
  stopping at its time (or iteration) limit is ``timeout``; Drake's INFO lines are kept
  off stderr unless the solve is verbose.

``options["cutoff"]`` (the exact backends; metres): only solutions whose longest hop is
below it are of interest (an upper bound on the longest-hop variable). A backend that finds
none reports ``infeasible``, "below the cutoff": no assignment of the model has a shorter
longest hop (for ``highs``, whose polyhedral cones underestimate every hop, this holds for
the exact cones too). The topology search sets it a useful gain below its best chain.

Solver output (SCIP's and HiGHS's logs, Drake's INFO lines) is shown only when asked:
``options["verbose"]``, or by default when the ``arm2air_opt`` logger is enabled for DEBUG
(``solve --verbose`` on the command line sets it).

The exact backends run in a child process (``_isolate``): a crash in a native solver
library becomes ``failed`` with the signal named, a hang past the time limit (plus
``GRACE_S`` and 5 % of the limit) ``timeout``; the caller lives on. The child gets the
model as arrays and returns the raw solution; decoding and status mapping happen here.

The SCIP wheel bundles IPOPT with MUMPS and METIS 5, and that METIS writes past a heap
block (valgrind: in ``libmetis__CreateCoarseGraph``, just after a block of
``SetupCoarseGraph``); glibc aborts at a later ``free`` when the write hits a chunk header.
MUMPS's automatic ordering picks METIS for the larger systems that SCIP's NLP heuristics
(``heur_mpec``) hand to IPOPT on maps of about 10 relays or more, which is how those maps
died with ``free(): invalid pointer``. So SCIP's IPOPT orders with AMD here
(``mumps_pivot_order 0`` through ``nlpi/ipopt/optfile``), which never calls METIS.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from ._conic_mip import ConicMIP, to_conic_mip
from ._corridor_model import CorridorProblem
from ._errors import InputError
from ._isolate import run_in_child
from ._result import Status

__all__ = ["BACKENDS", "CUTOFF_BACKENDS", "EXACT_BACKENDS", "CorridorSolution", "solve_corridor_problem"]

BACKENDS = ("scip", "highs", "drake-bnb", "gcs")
EXACT_BACKENDS = ("scip", "highs", "drake-bnb")
CUTOFF_BACKENDS = EXACT_BACKENDS            # the ones that take options["cutoff"]
# A child that outlives its own time limit by this (+ 5 % of the limit) is killed.
GRACE_S = 1.0
# Backends run in a child: the module each needs, and the child's task.
_ISOLATED = {"scip": ("pyscipopt", "_scip_task"), "highs": ("highspy", "_highs_task"),
             "drake-bnb": ("pydrake", "_drake_bnb_task")}
# IPOPT inside SCIP: order with AMD, never with the bundled METIS (see the module docstring).
_SCIP_IPOPT_OPTIONS = "mumps_pivot_order 0\n"
_LOG = logging.getLogger("arm2air_opt")


@dataclass(frozen=True, eq=False)
class CorridorSolution:
    """A backend's answer. ``relays`` (N, 3) and ``assignment`` (N+1,) are None when it
    found no solution. ``objective`` is the longest hop (m) of the returned solution,
    recomputed from its points; ``bound`` a proven lower bound on the model's optimum."""

    backend: str
    form: str
    status: Status
    relays: np.ndarray | None
    assignment: np.ndarray | None
    objective: float | None
    bound: float | None
    nodes: int | None
    time_s: float
    message: str = ""
    stats: dict = field(default_factory=dict)

    @property
    def gap(self) -> float | None:
        if self.objective is None or self.bound is None or self.objective <= 0:
            return None
        return max(0.0, (self.objective - self.bound) / self.objective)

    def to_dict(self) -> dict:
        return {
            "backend": self.backend, "form": self.form, "status": self.status.value,
            "objective_m": self.objective, "bound_m": self.bound, "gap": self.gap, "nodes": self.nodes,
            "time_s": self.time_s, "message": self.message,
            "assignment": None if self.assignment is None else self.assignment.tolist(), **self.stats,
        }


def solve_corridor_problem(
    problem: CorridorProblem, backend: str = "scip", *, form: str = "bigm", time_limit: float = 60.0,
    options: dict | None = None, compact: bool = False,
) -> CorridorSolution:
    """Solve the corridor model with the named backend (see the module docstring); ``form`` and
    ``compact``: how the algebraic backends get it written (``to_conic_mip``)."""
    if backend not in BACKENDS:
        raise InputError("backend", backend, f"must be one of {list(BACKENDS)}")
    if not time_limit > 0:
        raise InputError("time_limit", time_limit, "must be positive")
    if not isinstance(compact, bool):
        raise InputError("compact", compact, "must be True or False")
    sol = _dispatch(problem, backend, form, time_limit, dict(options or {}), compact)
    return replace(sol, stats={**sol.stats, "restriction": problem.restriction,
                               "allowed_pairs": problem.n_assignments})


def _dispatch(problem, backend, form, time_limit, options, compact) -> CorridorSolution:
    start = time.perf_counter()
    options.setdefault("verbose", _LOG.isEnabledFor(logging.DEBUG))
    empty = problem.empty_hops()
    if empty:
        return _no_solution(backend, form, Status.INFEASIBLE, start,
                            f"no free region is reachable for hop(s) {empty} (restriction: {problem.restriction})")
    if "cutoff" in options and backend not in CUTOFF_BACKENDS:
        raise InputError("options", "cutoff", f"is taken by the backends {list(CUTOFF_BACKENDS)}, not {backend!r}")
    try:
        if backend == "gcs":
            return _solve_gcs(problem, time_limit, options, start)
        mip = to_conic_mip(problem, form, compact=compact)
        cutoff = options.pop("cutoff", None)
        if cutoff is None:
            return _solve_in_child(problem, mip, backend, time_limit, options, start)
        ub = mip.ub.copy()
        ub[mip.d_index] = min(ub[mip.d_index], float(cutoff))
        sol = _solve_in_child(problem, replace(mip, ub=ub), backend, time_limit, options, start)
        return sol if sol.relays is not None else replace(sol, message=f"{sol.message} below the cutoff {cutoff:.6g} m")
    except ImportError as exc:
        return _no_solution(backend, form, Status.FAILED, start, f"backend unavailable: {exc}")
    except Exception as exc:  # a backend's own failure becomes a status, as promised
        return _no_solution(backend, form, Status.FAILED, start, f"{type(exc).__name__}: {exc}")


def _no_solution(backend, form, status, start, message, **stats) -> CorridorSolution:
    return CorridorSolution(backend, form, status, None, None, None, stats.pop("bound", None),
                            stats.pop("nodes", None), time.perf_counter() - start, message, stats)


def _longest_hop(problem: CorridorProblem, relays: np.ndarray) -> float:
    chain = np.vstack([problem.gateway, relays, problem.target])
    return float(np.max(np.linalg.norm(np.diff(chain, axis=0), axis=1)))


def _finish(problem, mip, backend, status, z, bound, nodes, start, message="", **stats) -> CorridorSolution:
    relays, assignment = mip.decode(z, problem.n_hops)
    return CorridorSolution(backend, mip.form, status, relays, assignment, _longest_hop(problem, relays),
                            bound, nodes, time.perf_counter() - start, message, {**mip.info, **stats})


# --------------------------------------------------------------------------------------
# The exact backends, each in a child process


def _solve_in_child(problem, mip: ConicMIP, backend, time_limit, options, start) -> CorridorSolution:
    module, task = _ISOLATED[backend]
    if importlib.util.find_spec(module) is None:   # checked here: the child could import what this process hides
        raise ImportError(f"No module named {module!r}")
    payload = {**_mip_payload(mip), "gateway": problem.gateway, "target": problem.target,
               "n_hops": problem.n_hops, **_options_payload(options)}
    grace = 0.0 if backend == "drake-bnb" else GRACE_S + 0.05 * time_limit    # B&B has no limit of its own
    out = run_in_child(f"{__name__}:{task}", payload, deadline=start + time_limit, grace_s=grace)
    if options.get("verbose") and out.log:
        sys.stderr.write(out.log)
    if out.kind == "ok":
        finish = {"scip": _finish_scip, "highs": _finish_highs, "drake-bnb": _finish_drake_bnb}[backend]
        sol = finish(problem, mip, out.result, start)
        return replace(sol, stats={**sol.stats, "isolation_overhead_s": out.overhead_s})
    if out.kind == "error":
        unavailable = out.error_type in ("ImportError", "ModuleNotFoundError")
        return _no_solution(backend, mip.form, Status.FAILED, start,
                            f"backend unavailable: {out.message}" if unavailable else out.message)
    if out.kind == "timeout":
        return _no_solution(backend, mip.form, Status.TIMEOUT, start,
                            f"{backend} did not finish within its {time_limit:g} s limit: {out.message}")
    return _no_solution(backend, mip.form, Status.FAILED, start, f"{backend} crashed: {out.message}",
                        signal=out.signal)


def _mip_payload(mip: ConicMIP) -> dict:
    """The model as flat arrays (see ``_mip_from_payload``); the cones' G stacked row-wise."""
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


def _mip_from_payload(p: dict) -> ConicMIP:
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


def _task_options(p: dict) -> dict:
    options = dict(p["options"])
    if "warm_z" in p:
        options["warm_z"] = p["warm_z"]
    return options


# --------------------------------------------------------------------------------------
# SCIP

_SCIP_STATUS = {
    "optimal": Status.OPTIMAL, "gaplimit": Status.OPTIMAL, "infeasible": Status.INFEASIBLE,
    "timelimit": Status.TIMEOUT, "nodelimit": Status.TIMEOUT, "memlimit": Status.FAILED,
    "userinterrupt": Status.FAILED, "unbounded": Status.FAILED, "inforunbd": Status.FAILED,
}


def _scip_task(p: dict, time_left: float, folder: str) -> dict:
    """In the child: the ``ConicMIP`` with its cones as convex quadratic constraints."""
    from pyscipopt import Model, quicksum

    options = _task_options(p)
    mip = _mip_from_payload(p)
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


def _finish_scip(problem, mip, r: dict, start) -> CorridorSolution:
    code = r["code"]
    status = _SCIP_STATUS.get(code, Status.FAILED)
    if "z" not in r:
        return _no_solution("scip", mip.form, status, start, f"SCIP status {code!r}, no solution",
                            bound=r["bound"], nodes=r["nodes"])
    return _finish(problem, mip, "scip", status, r["z"], r["bound"], r["nodes"], start, f"SCIP status {code!r}",
                   scip_status=code, solving_time_s=r["solving_time_s"])


# --------------------------------------------------------------------------------------
# HiGHS, polyhedral outer approximation of the cones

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


def _highs_task(p: dict, time_left: float, folder: str) -> dict:
    """In the child: the outer-approximation loop; returns the last MILP's solution."""
    import highspy

    start = time.perf_counter()
    options = _task_options(p)
    mip = _mip_from_payload(p)
    n_hops, gateway, target = int(p["n_hops"]), p["gateway"], p["target"]
    rtol = float(options.get("oa_rtol", 1e-3))
    max_rounds = int(options.get("oa_rounds", 20))
    h = highspy.Highs()
    h.silent()
    h.setOptionValue("output_flag", bool(options.get("verbose", False)))
    h.setOptionValue("threads", 1)
    h.setOptionValue("mip_rel_gap", float(options.get("mip_rel_gap", 1e-6)))
    h.setOptionValue("random_seed", int(options.get("seed", 0)))
    # Root work that does not pay on these small corridor MILPs: lifting in probing, the
    # analytic centre and the feasibility-jump heuristic. Without them the topology search's
    # MILPs took 30 % less time for the same optima (10 MILPs of 5 maps, 5.9 -> 4.1 s).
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


def _finish_highs(problem, mip, r: dict, start) -> CorridorSolution:
    code, rounds = r["code"], r["rounds"]
    status = _HIGHS_STATUS.get(code, Status.FAILED)
    if "z" not in r:
        return _no_solution("highs", mip.form, status, start, f"HiGHS status {code}, no solution",
                            bound=r["bound"], nodes=r["nodes"], oa_rounds=rounds)
    sol = _finish(problem, mip, "highs", status, r["z"], r["bound"], r["nodes"], start, f"HiGHS status {code}",
                  highs_status=code, oa_rounds=rounds)
    if status is Status.OPTIMAL and sol.gap is not None and sol.gap > r["rtol"]:
        # Out of refinement rounds: optimal for the polyhedral model only.
        sol = replace(sol, status=Status.FEASIBLE,
                      message=sol.message + f"; outer approximation gap {sol.gap:.2e} after {rounds} rounds")
    return sol


# --------------------------------------------------------------------------------------
# Drake MathematicalProgram + MixedIntegerBranchAndBound


def _drake_bnb_task(p: dict, time_left: float, folder: str) -> dict:
    """In the child, which is killed at the limit: B&B has no time limit of its own."""
    import logging

    from pydrake.solvers import ClarabelSolver, MathematicalProgram, MixedIntegerBranchAndBound, SolutionResult

    if not _task_options(p).get("verbose", False):
        logging.getLogger("drake").setLevel(logging.WARNING)
    mip = _mip_from_payload(p)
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


def _finish_drake_bnb(problem, mip, r: dict, start) -> CorridorSolution:
    code = r["code"]
    if code != "ok":
        status = Status.INFEASIBLE if "Infeasible" in code else Status.FAILED
        return _no_solution("drake-bnb", mip.form, status, start, f"MixedIntegerBranchAndBound: {code}")
    # Branch and bound to completion proves optimality: the bound is the optimum itself.
    return _finish(problem, mip, "drake-bnb", Status.OPTIMAL, r["z"], r["cost"], None, start,
                   "MixedIntegerBranchAndBound solved to optimality")


# --------------------------------------------------------------------------------------
# Drake GraphOfConvexSets over the layered graph


def _solve_gcs(problem: CorridorProblem, time_limit, options, start) -> CorridorSolution:
    from pydrake.geometry.optimization import GraphOfConvexSets, GraphOfConvexSetsOptions, HPolyhedron, Point
    from pydrake.solvers import Binding, ClarabelSolver, Constraint, LorentzConeConstraint, SolverOptions

    n, H = problem.n_relays, problem.n_hops
    gcs = GraphOfConvexSets()
    source = gcs.AddVertex(Point(np.zeros(1)), "source")
    target = gcs.AddVertex(Point(np.zeros(1)), "target")
    # Vertex (h, r): (p, q, D) in R^7 with p, q in region r and 0 <= D <= r_max; p = g on
    # the first layer and q = t on the last; ||q - p|| <= D.
    cone = np.zeros((4, 7))
    cone[0, 6] = 1.0
    cone[1:, 3:6] = np.eye(3)
    cone[1:, 0:3] = -np.eye(3)
    layers: list[dict[int, object]] = []
    for h in range(H):
        layer = {}
        for r in np.flatnonzero(problem.allowed[h]):
            rows = np.any(problem.A[r] != 0, axis=1)
            Ar, br = problem.A[r][rows], problem.b[r][rows]
            A = np.zeros((2 * len(br) + 2, 7))
            A[:len(br), 0:3] = Ar
            A[len(br):2 * len(br), 3:6] = Ar
            A[-2, 6], A[-1, 6] = 1.0, -1.0
            b = np.concatenate([br, br, [problem.r_max, 0.0]])
            for fixed, cols in ((h == 0, slice(0, 3)), (h == n, slice(3, 6))):
                if fixed:
                    point = problem.gateway if cols.start == 0 else problem.target
                    E = np.zeros((6, 7))
                    E[:3, cols], E[3:, cols] = np.eye(3), -np.eye(3)
                    A = np.vstack([A, E])
                    b = np.concatenate([b, point, -point])
            v = gcs.AddVertex(HPolyhedron(A, b), f"h{h}_r{r}")
            v.AddConstraint(Binding[Constraint](LorentzConeConstraint(cone, np.zeros(4)), v.x()))
            layer[int(r)] = v
        layers.append(layer)
    for r, v in layers[0].items():
        e = gcs.AddEdge(source, v, f"s_r{r}")
        e.AddCost(e.xv()[6])
    for h in range(H - 1):
        for r, u in layers[h].items():
            for s, v in layers[h + 1].items():
                if problem.adjacent[r, s]:
                    e = gcs.AddEdge(u, v, f"h{h}_r{r}_r{s}")
                    for d in range(3):
                        e.AddConstraint(e.xu()[3 + d] == e.xv()[d])
                    e.AddConstraint(e.xu()[6] == e.xv()[6])
    for r, u in layers[H - 1].items():
        gcs.AddEdge(u, target, f"r{r}_t")

    left = time_limit - (time.perf_counter() - start)
    if left <= 0:
        return _no_solution("gcs", "relaxation", Status.TIMEOUT, start,
                            f"building the graph ({gcs.num_vertices()} vertices) took the whole {time_limit:g} s limit")
    opts = GraphOfConvexSetsOptions()
    opts.convex_relaxation = True
    opts.preprocessing = bool(options.get("preprocessing", False))
    opts.max_rounded_paths = 0
    opts.solver = ClarabelSolver()
    solver_options = SolverOptions()
    solver_options.SetOption(ClarabelSolver().solver_id(), "time_limit", float(max(left, 0.1)))
    opts.solver_options = solver_options
    with _drake_log_level(bool(options.get("verbose", False))):
        relaxation = gcs.SolveShortestPath(source, target, opts)
    relax_s = time.perf_counter() - start
    if not relaxation.is_success():
        status, why = _gcs_status(relaxation)
        return _no_solution("gcs", "relaxation", status, start, f"GCS relaxation: {why}")
    bound = float(relaxation.get_optimal_cost())
    opts.max_rounded_paths = int(options.get("rounded_paths", 10))
    opts.rounding_seed = int(options.get("seed", 0))
    best = None
    with _drake_log_level(bool(options.get("verbose", False))):
        paths = gcs.SamplePaths(source, target, relaxation, opts)
        for path in paths:
            if time.perf_counter() - start > time_limit:
                break
            res = gcs.SolveConvexRestriction(path, opts)
            if res.is_success() and (best is None or res.get_optimal_cost() < best[0]):
                best = (res.get_optimal_cost(), path, res)
    if best is None:
        status = Status.TIMEOUT if time.perf_counter() - start > time_limit else Status.FAILED
        return _no_solution("gcs", "relaxation", status, start,
                            f"none of {len(paths)} rounded paths had a feasible convex restriction", bound=bound)
    _, path, res = best
    relays = np.zeros((n, 3))
    assignment = np.zeros(H, dtype=int)
    for h, edge in enumerate(path[1:]):                 # edge into layer-(h+1) vertex or target
        u = edge.u()
        xu = res.GetSolution(u.x())
        assignment[h] = int(u.name().split("_r")[1])
        if h < n:
            relays[h] = xu[3:6]
    objective = _longest_hop(problem, relays)
    gap = (objective - bound) / objective if objective > 0 else 0.0
    status = Status.OPTIMAL if gap <= 1e-6 else Status.FEASIBLE
    return CorridorSolution("gcs", "relaxation", status, relays, assignment, objective, bound, None,
                            time.perf_counter() - start, f"best of {len(paths)} rounded paths",
                            {"vertices": gcs.num_vertices(), "edges": gcs.num_edges(), "relaxation_s": relax_s,
                             "rounded_paths": len(paths)})


# Clarabel's own status (its solver details) where Drake reports kSolverSpecificError.
_CLARABEL_STATUS = {"MaxTime": Status.TIMEOUT, "MaxIterations": Status.TIMEOUT, "PrimalInfeasible": Status.INFEASIBLE}


def _gcs_status(result) -> tuple[Status, str]:
    """The status of a failed GCS relaxation and what to say: Drake's code, and Clarabel's."""
    code = str(result.get_solution_result())
    if "Infeasible" in code:
        return Status.INFEASIBLE, code
    try:
        clarabel = str(result.get_solver_details().status)
    except (AttributeError, RuntimeError, TypeError):  # another solver, or no details
        return Status.FAILED, code
    status = _CLARABEL_STATUS.get(clarabel, Status.FAILED)
    if status is Status.TIMEOUT:
        return status, f"Clarabel stopped at its limit ({clarabel}; {code})"
    return status, f"{code} (Clarabel: {clarabel})"


@contextmanager
def _drake_log_level(verbose: bool):
    """Drake logs INFO lines at every GCS solve; keep WARNING and above unless verbose."""
    logger = logging.getLogger("drake")
    old = logger.level
    logger.setLevel(logging.INFO if verbose else logging.WARNING)  # Drake syncs its C++ level to this
    try:
        yield
    finally:
        logger.setLevel(old)
