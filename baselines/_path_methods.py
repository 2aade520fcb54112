"""The common end of every path-planning baseline: a collision-free path becomes N relays,
is polished by the same refinement NLP as every method, and is verified.

The runtime of a planning baseline covers the whole procedure that produces its final
chain (search, conversion, refinement, verification), as in the paper.
"""

from __future__ import annotations

import numpy as np

import arm2air_opt as ao

__all__ = ["refine_path"]


def refine_path(ctx: ao.SolveContext, waypoints: np.ndarray | None, *, planner: str, reason: str = "") -> ao.Result:
    """``waypoints`` (M, 3), gateway first and target last, as a verified Result.

    Two conversions of the path into N relays, as the literature does both: the path cut
    greedily into line-of-sight hops of at most r_max and spread over the N+1 hops
    (``ao.path_to_chain``; when the path needs more hops than that there is no such chain),
    and the N relays taken evenly by arc length (``ao.resample_path``; then a hop may lack
    line of sight, and the polish must find it). Each is polished (``ctx.polish``: range,
    rate, separation, altitude, bounds and each hop in a free region, the movement term
    anchored at that chain) and the better verified chain is reported, so no planner loses
    by the conversion. ``reason`` says why there is no path when there is none.
    """
    if waypoints is None:
        fail = ao.Status.TIMEOUT if ctx.out_of_time(planner) else ao.Status.INFEASIBLE
        return ctx.result(None, fail_status=fail, message=f"{planner}: {reason or 'no path found'}")
    waypoints = np.asarray(waypoints, dtype=float)
    ctx.record.method_stats["path_points"] = int(len(waypoints))
    ctx.record.method_stats["path_length_m"] = float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1)))
    with ctx.timed("path_to_chain"):
        starts = []
        hop_chain, why = ao.path_to_chain(ctx.scenario, waypoints)
        if hop_chain is not None:
            starts.append((f"{planner} path, line-of-sight hops", hop_chain[1:-1]))
        else:
            ctx.record.method_stats["hop_cut"] = why
        starts.append((f"{planner} path, resampled by arc length",
                       ao.resample_path(waypoints, ctx.scenario.relays + 2)[1:-1]))
    best = None
    for label, relays in starts:
        best = ao.better(best, ctx.verify(label, relays, relays))
        if not ctx.out_of_time("polish"):
            best = ao.better(best, ctx.polish(label + " + polish", relays, relays))
    # a chain that fails the verifier is reported infeasible, as for every baseline
    return ctx.result(best, fail_status=ao.Status.INFEASIBLE, message=f"{planner}: kept {best.label}")
