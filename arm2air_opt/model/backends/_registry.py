"""The backends by name, and ``solve_corridor_problem``, which runs the one named."""

from __future__ import annotations

import logging
import time
from dataclasses import replace

from ..._errors import InputError
from ...scene._result import Status
from .._conic_mip import to_conic_mip
from .._corridor_model import CorridorProblem
from ._child import solve_in_child
from ._drake_bnb import DRAKE_BNB
from ._gcs import solve_gcs
from ._highs import HIGHS
from ._scip import SCIP
from ._solution import CorridorSolution, no_solution

__all__ = ["BACKENDS", "CUTOFF_BACKENDS", "EXACT_BACKENDS", "solve_corridor_problem"]

# The exact backends, each run in a child process; gcs runs here (it is not a certificate).
_CHILD = {spec.name: spec for spec in (SCIP, HIGHS, DRAKE_BNB)}
BACKENDS = (*_CHILD, "gcs")
EXACT_BACKENDS = tuple(_CHILD)
CUTOFF_BACKENDS = EXACT_BACKENDS            # the ones that take options["cutoff"]
_LOG = logging.getLogger("arm2air_opt")


def solve_corridor_problem(
    problem: CorridorProblem, backend: str = "scip", *, form: str = "bigm", time_limit: float = 60.0,
    options: dict | None = None, compact: bool = False,
) -> CorridorSolution:
    """Solve the corridor model with the named backend (see ``arm2air_opt.model.backends``); ``form`` and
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
        return no_solution(backend, form, Status.INFEASIBLE, start,
                           f"no free region is reachable for hop(s) {empty} (restriction: {problem.restriction})")
    if "cutoff" in options and backend not in CUTOFF_BACKENDS:
        raise InputError("options", "cutoff", f"is taken by the backends {list(CUTOFF_BACKENDS)}, not {backend!r}")
    try:
        if backend == "gcs":
            return solve_gcs(problem, time_limit, options, start)
        mip = to_conic_mip(problem, form, compact=compact)
        cutoff = options.pop("cutoff", None)
        if cutoff is None:
            return solve_in_child(problem, mip, _CHILD[backend], time_limit, options, start)
        ub = mip.ub.copy()
        ub[mip.d_index] = min(ub[mip.d_index], float(cutoff))
        sol = solve_in_child(problem, replace(mip, ub=ub), _CHILD[backend], time_limit, options, start)
        return sol if sol.relays is not None else replace(sol, message=f"{sol.message} below the cutoff {cutoff:.6g} m")
    except ImportError as exc:
        return no_solution(backend, form, Status.FAILED, start, f"backend unavailable: {exc}")
    except Exception as exc:  # a backend's own failure becomes a status, as promised
        return no_solution(backend, form, Status.FAILED, start, f"{type(exc).__name__}: {exc}")

