"""IMPC-MD, part 1: the relay topology by a minimum-edge RRT* (see ``baselines._impc_md``'s
docstring for the method and where each choice comes from)."""

from __future__ import annotations

import math
import time

import numpy as np

import arm2air_opt as ao

__all__ = ["min_edge_topology"]

_RANGE_SAFETY = 1.0 - 1e-3          # ranges a hair inside r_max, so rounding never breaks range


def min_edge_topology(scenario: ao.Scenario, rng: np.random.Generator, time_s: float, *, clearance_m: float | None = None,
                      max_iter: int = 3000, goal_rate: float = 0.15, stats: dict | None = None) -> np.ndarray | None:
    """The fewest-edge chain of way nodes from the gateway to the target (ties: the shorter),
    as an (E+1, 3) array, the gateway first and the target last. Every edge is at most r_max
    long and free of the buildings grown by ``clearance_m`` (default: the scenario's). Returns None when no chain was
    found within ``max_iter`` iterations or ``time_s`` seconds. The tree statistics go into
    ``stats`` when it is given.

    As the authors' RRT*: the tree is rooted at the target and grows toward the gateway; the
    step is r_max / 2 (their ``expand_dis = r_c / 2``), taken in full toward each sample; the
    near radius is r_max; with no path yet the gateway is sampled at ``goal_rate``, and once a
    path exists samples come from the informed ellipsoid of the best path's length; parent
    choice and rewiring use the lexicographic (edges, length) cost. Unlike their code, a rewire
    passes its change on to the subtree, and every node that sees the gateway stays a
    candidate end (see ``baselines._impc_md``)."""
    if not isinstance(scenario, ao.Scenario):
        raise ao.InputError("scenario", type(scenario).__name__, "must be a Scenario")
    if not isinstance(rng, np.random.Generator):
        raise ao.InputError("rng", type(rng).__name__, "must be a numpy.random.Generator")
    if isinstance(time_s, bool) or not (isinstance(time_s, (int, float)) and time_s > 0 and math.isfinite(time_s)):
        raise ao.InputError("time_s", time_s, "must be a positive number of seconds")
    if isinstance(max_iter, bool) or not (isinstance(max_iter, (int, np.integer)) and max_iter >= 0):
        raise ao.InputError("max_iter", max_iter, "must be an integer >= 0")
    if not (isinstance(goal_rate, (int, float)) and 0.0 <= goal_rate <= 1.0):
        raise ao.InputError("goal_rate", goal_rate, "must lie in [0, 1]")
    t0 = time.perf_counter()
    valid = ao.PlannerValidity(scenario, clearance_m)
    reach = scenario.r_max * _RANGE_SAFETY
    step = reach / 2.0
    g, t = scenario.gateway.astype(float), scenario.target.astype(float)
    lo, hi = valid.lower, valid.upper
    info = stats if stats is not None else {}
    info.update(rrt_iterations=0, rrt_tree_nodes=1, found_at_iteration=None)

    if np.linalg.norm(g - t) <= reach and valid.segment_free(t, g):
        info["found_at_iteration"] = 0
        info["rrt_time_s"] = time.perf_counter() - t0
        return np.vstack([g, t])

    cap = int(max_iter) + 1
    pos = np.empty((cap, 3))
    parent = np.full(cap, -1, dtype=np.int64)
    num = np.zeros(cap, dtype=np.int64)        # edges to the root (the target)
    cost = np.zeros(cap)                       # length to the root
    children: list[list[int]] = [[]]
    pos[0] = t
    n = 1
    ends: list[int] = []                       # nodes that see the gateway within range

    def best_end() -> tuple[int, int, float]:
        if not ends:
            return -1, 0, math.inf
        idx = np.array(ends)
        length = cost[idx] + np.linalg.norm(pos[idx] - g, axis=1)
        order = np.lexsort((length, num[idx]))
        k = idx[order[0]]
        return int(k), int(num[k]) + 1, float(length[order[0]])

    # the informed ellipsoid of the gateway-target pair (Gammell et al.), as in the authors' code
    c_min = float(np.linalg.norm(g - t))
    centre = (g + t) / 2.0
    a1 = (g - t) / c_min
    rot = _rotation_to(a1)

    def sample(c_best: float) -> np.ndarray:
        if math.isfinite(c_best) and c_best - c_min > 1e-5:
            radii = np.array([c_best / 2.0] + [math.sqrt(c_best**2 - c_min**2) / 2.0] * 2)
            for _ in range(20):
                ball = rng.normal(size=3)
                ball *= rng.uniform() ** (1.0 / 3.0) / np.linalg.norm(ball)
                x = rot @ (radii * ball) + centre
                if lo[2] < x[2] < hi[2]:
                    return x
        if rng.uniform() < goal_rate:
            return g.copy()
        return rng.uniform(lo, hi)

    it = 0
    for it in range(1, int(max_iter) + 1):
        if time.perf_counter() - t0 > time_s:
            it -= 1
            break
        _, _, c_best = best_end()
        x_rand = sample(c_best)
        d2 = np.sum((pos[:n] - x_rand) ** 2, axis=1)
        near_i = int(np.argmin(d2))
        direction = x_rand - pos[near_i]
        norm = float(np.linalg.norm(direction))
        if norm < 1e-12:
            continue
        x_new = pos[near_i] + step * direction / norm
        if not valid.point_valid(x_new) or not valid.segment_free(pos[near_i], x_new):
            continue
        dist = np.linalg.norm(pos[:n] - x_new, axis=1)
        near = np.flatnonzero(dist <= reach)
        # parent: the fewest edges, then the shortest, among the near nodes it sees
        order = near[np.lexsort((cost[near] + dist[near], num[near]))]
        chosen = -1
        for chunk in (order[:8], order[8:]):
            if len(chunk) == 0:
                continue
            free = valid.segments_free(np.broadcast_to(x_new, (len(chunk), 3)), pos[chunk])
            if free.any():
                chosen = int(chunk[np.argmax(free)])
                break
        if chosen < 0:
            continue
        k_new = n
        pos[k_new] = x_new
        parent[k_new] = chosen
        num[k_new] = num[chosen] + 1
        cost[k_new] = cost[chosen] + dist[chosen]
        children.append([])
        children[chosen].append(k_new)
        n += 1
        # rewire: near nodes that reach the root in fewer edges (or shorter) through the new node
        others = near[near != chosen]
        via_num = num[k_new] + 1
        via_cost = cost[k_new] + dist[others]
        better = (via_num < num[others]) | ((via_num == num[others]) & (via_cost < cost[others] - 1e-9))
        cand = others[better]
        if len(cand):
            free = valid.segments_free(np.broadcast_to(x_new, (len(cand), 3)), pos[cand])
            for j, c_via in zip(cand[free], (cost[k_new] + dist[cand[free]])):
                j = int(j)
                d_num, d_cost = via_num - num[j], c_via - cost[j]
                children[parent[j]].remove(j)
                parent[j] = k_new
                children[k_new].append(j)
                stack = [j]
                while stack:                   # the subtree moves with its root
                    q = stack.pop()
                    num[q] += d_num
                    cost[q] += d_cost
                    stack.extend(children[q])
        if np.linalg.norm(x_new - g) <= reach and valid.segment_free(x_new, g):
            ends.append(k_new)
            if info["found_at_iteration"] is None:
                info["found_at_iteration"] = it
    info["rrt_iterations"] = it
    info["rrt_tree_nodes"] = n
    info["rrt_time_s"] = time.perf_counter() - t0
    k, _, _ = best_end()
    if k < 0:
        return None
    nodes = [g]
    while k >= 0:
        nodes.append(pos[k].copy())
        k = int(parent[k])
    return np.array(nodes)


def _rotation_to(a1: np.ndarray) -> np.ndarray:
    """A rotation whose first column is the unit vector ``a1``."""
    helper = np.eye(3)[int(np.argmin(np.abs(a1)))]
    a2 = np.cross(a1, helper)
    a2 /= np.linalg.norm(a2)
    return np.column_stack([a1, a2, np.cross(a1, a2)])
