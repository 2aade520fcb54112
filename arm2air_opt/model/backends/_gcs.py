"""``gcs``: Drake ``GraphOfConvexSets`` over the layered graph (vertex = hop h in region r); the
convex relaxation gives a lower bound, sampled paths are solved as convex restrictions and the
best one is kept. Not a certificate unless the gap closes. Clarabel stopping at its time (or
iteration) limit is ``timeout``; Drake's INFO lines are kept off stderr unless verbose."""

from __future__ import annotations

import logging
import time
from contextlib import contextmanager

import numpy as np

from ...scene._result import Status
from .._corridor_model import CorridorProblem
from ._solution import CorridorSolution, longest_hop, no_solution

__all__ = ["solve_gcs"]


def solve_gcs(problem: CorridorProblem, time_limit, options, start) -> CorridorSolution:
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
        return no_solution("gcs", "relaxation", Status.TIMEOUT, start,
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
        return no_solution("gcs", "relaxation", status, start, f"GCS relaxation: {why}")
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
        return no_solution("gcs", "relaxation", status, start,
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
    objective = longest_hop(problem, relays)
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
