"""A cheap constructive feasibility certificate: a coarse free-space grid path, cut into
line-of-sight hops of at most r_max, then spread over the N+1 hops of a relay chain.

It is one client of the planners' shared pieces (``FreeGrid``, ``path_to_chain``) and a
simple heuristic chain for tables. It is not one of the baselines (those live in
``baselines``).
"""

from __future__ import annotations

import time

from ..planning._routes import grid_route_chain
from ..scene._metrics import evaluate
from ..scene._result import Result, Status
from ..scene._scenario import Scenario

__all__ = ["coarse_chain"]


def coarse_chain(scenario: Scenario) -> Result:
    """Method ``"coarse-grid"``: FEASIBLE with a verified chain, or INFEASIBLE with the reason."""
    t0 = time.perf_counter()
    chain, why, stats = grid_route_chain(scenario)
    timings = {"grid_route": time.perf_counter() - t0}
    if chain is None:
        return Result("coarse-grid", Status.INFEASIBLE, None, None, {**timings, "total": timings["grid_route"]},
                      stats, why)
    metrics = evaluate(scenario, chain)
    timings["total"] = time.perf_counter() - t0
    if metrics.feasible:
        return Result("coarse-grid", Status.FEASIBLE, chain, metrics, timings, stats)
    return Result("coarse-grid", Status.INFEASIBLE, chain, metrics, timings, stats,
                  message="; ".join(metrics.violations(scenario)))
