"""What ``studies.bench_start`` measures beside the solves: the CPU time of a solve with its
helper processes, and the learned model's own metrics against a map's best known chain (the
relay error, the side on which each building in the way is passed, the bottleneck after one
fixed-assignment polish, the ranking of the K hypotheses)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

import arm2air_opt as ao

__all__ = ["DETOUR_SIDES", "fresh_copy", "model_metrics", "passing_sides", "relay_rmse", "tree_cpu_s"]

DETOUR_SIDES = {1: "left", -1: "right", 0: "over"}
_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def fresh_copy(scn: ao.Scenario) -> ao.Scenario:
    """The same map as a new object: corridors, grown parts and the learned start's features
    are cached per scenario object, so every solve of a copy builds them itself."""
    return ao.scenario_from_dict(ao.scenario_to_dict(scn))


def _children(pid: str) -> list[str]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += (task / "children").read_text().split()
        except OSError:
            continue
    return out


def tree_cpu_s() -> float:
    """CPU seconds of this process and of its children, live and reaped (s). The topology
    search and ``micp`` run in helper processes that outlive a solve, so ``process_time`` alone
    would leave their work out; the difference of two readings is what a solve used. Without
    ``/proc`` (not Linux) only this process and its reaped children are counted."""
    t = os.times()
    total = time.process_time() + t.children_user + t.children_system
    todo = _children("self")
    while todo:
        pid = todo.pop()
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue            # ended meanwhile: its time is in the reaped children's above
        total += sum(int(v) for v in fields[11:15]) / _CLK_TCK      # utime stime cutime cstime
        todo += _children(pid)
    return total


def relay_rmse(pred: np.ndarray, target: np.ndarray) -> float:
    """sqrt((1/N) sum_i ||x_i - y_i||^2) of two (N, 3) relay arrays, metres."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(pred) - np.asarray(target)) ** 2, axis=1))))


def _cut(s: np.ndarray, o: np.ndarray, at: float) -> tuple[float, float] | None:
    """The range of ``o`` on the convex hull of the points (s, o) where s = ``at`` (None where
    the hull does not reach it): its ends lie on segments between pairs of the points."""
    i, j = np.nonzero((s[:, None] - at) * (s[None, :] - at) <= 0)
    if len(i) == 0:
        return None
    ds = s[j] - s[i]
    w = np.where(np.abs(ds) > 1e-12, (at - s[i]) / np.where(np.abs(ds) > 1e-12, ds, 1.0), 0.0)
    vals = o[i] + w * (o[j] - o[i])
    return float(vals.min()), float(vals.max())


def passing_sides(scn: ao.Scenario, chains: list[np.ndarray]) -> np.ndarray:
    """(P, C) side on which each chain passes each building part in the way: +1 left of the
    gateway-target line (looking from the gateway), -1 right, 0 over it (or, for an unverified
    chain, through it).

    A part is in the way where the plan view of the gateway-target segment crosses its
    footprint and its roof is above the segment there. At the middle of that crossing (along
    the line, s_b) a chain's plan position is taken where its polyline first reaches s_b; the
    side is where that point lies against the footprint's cut at s_b. P may be 0."""
    g, t = scn.gateway, scn.target
    axis = (t - g)[:2]
    span = float(np.linalg.norm(axis))
    if span == 0:
        return np.zeros((0, len(chains)), dtype=int)
    u = axis / span
    left = np.array([-u[1], u[0]])
    polylines = []
    for chain in chains:
        p = np.asarray(chain, dtype=float)
        polylines.append(((p[:, :2] - g[:2]) @ u, (p[:, :2] - g[:2]) @ left))
    rows = []
    for building in scn.buildings:
        for part in building.parts:
            v = np.asarray(part.vertices, dtype=float)
            s, o = (v[:, :2] - g[:2]) @ u, (v[:, :2] - g[:2]) @ left
            line = _cut(o, s, 0.0)              # the s-range where the line runs over the footprint
            if line is None or o.min() >= 0 or o.max() <= 0:
                continue
            lo, hi = max(line[0], 0.0), min(line[1], span)
            if lo > hi:
                continue
            s_b = 0.5 * (lo + hi)
            if float(v[:, 2].max()) <= g[2] + (t[2] - g[2]) * s_b / span:
                continue                        # the line passes over the roof
            o_lo, o_hi = _cut(s, o, s_b)
            sides = []
            for cs, co in polylines:
                k = next(k for k in range(len(cs) - 1) if (cs[k] - s_b) * (cs[k + 1] - s_b) <= 0)
                w = 0.0 if cs[k + 1] == cs[k] else (s_b - cs[k]) / (cs[k + 1] - cs[k])
                at = co[k] + w * (co[k + 1] - co[k])
                sides.append(1 if at > o_hi else -1 if at < o_lo else 0)
            rows.append(sides)
    return np.array(rows, dtype=int).reshape(len(rows), len(chains))


def _polished_c_bot(ctx: ao.SolveContext, relays: np.ndarray) -> float:
    """The verified bottleneck (bit/s, 0 if infeasible) of one IPOPT polish from ``relays``
    with the assignment the pipeline gives the chain (its hops' regions, or the repair)."""
    assignment, _ = ao.hop_assignment(ctx.problem, ctx.chain(relays))
    cand = ctx.polish("fixed-assignment polish", relays, assignment=assignment)
    return float(cand.metrics.c_eff_bps) if cand.feasible else 0.0


def model_metrics(scn: ao.Scenario, provider, best_chain: np.ndarray, time_limit: float) -> dict:
    """The learned model's direct output on ``scn`` against ``best_chain`` ((N+2, 3), the best
    verified chain known): relay RMSE of the score head's top-1, of the pipeline's first
    (``ao.proposal_order``), of the best of K and of the straight chain; the side agreement of
    top-1, of the straight chain and of any of the K with the best chain on each part in the way
    (:func:`passing_sides`), and the parts top-1 goes through where the best chain passes
    beside; the bottleneck (bit/s) after one fixed-assignment polish of each hypothesis and of
    the straight chain; the score head's probabilities."""
    scn = fresh_copy(scn)
    prop = provider.proposals(scn)
    target = np.asarray(best_chain, dtype=float)[1:-1]
    straight = ao.straight_chain(scn)[1:-1]
    errs = [relay_rmse(h, target) for h in prop.relays]
    ctx = ao.SolveContext(scn, method="arm2air", time_limit=time_limit, options=ao.RefineOptions())
    chains = [ao.as_chain(scn, h) for h in prop.relays]
    first = int(ao.proposal_order(ctx.problem, chains, prop.probabilities, ao.RefineOptions())[0])
    polished = [_polished_c_bot(ctx, h) for h in prop.relays]
    sides = passing_sides(scn, [best_chain, ao.straight_chain(scn), *chains])
    probs = [] if prop.probabilities is None else [float(p) for p in prop.probabilities]
    return {
        "k": len(prop.relays),
        "rmse_top1_m": errs[0], "rmse_first_m": errs[first], "rmse_best_m": min(errs),
        "rmse_straight_m": relay_rmse(straight, target),
        "top1_best_of_k": bool(errs[0] <= min(errs)), "first_best_of_k": bool(errs[first] <= min(errs)),
        "parts_in_way": int(sides.shape[0]),
        "side_top1_agree": int(np.sum(sides[:, 2] == sides[:, 0])),
        "side_straight_agree": int(np.sum(sides[:, 1] == sides[:, 0])),
        # where top-1 misses: through the part (as the straight chain) or on the other side
        "side_top1_through": int(np.sum((sides[:, 2] == 0) & (sides[:, 0] != 0))),
        "side_any_of_k_agree": int(np.sum(np.any(sides[:, 2:] == sides[:, :1], axis=1))),
        "best_sides": [DETOUR_SIDES[int(x)] for x in sides[:, 0]],
        "polish_top1_bps": polished[0], "polish_best_bps": max(polished),
        "polish_top1_best_of_k": bool(polished[0] >= max(polished)),
        "polish_straight_bps": _polished_c_bot(ctx, straight),
        "probabilities": probs,
    }
