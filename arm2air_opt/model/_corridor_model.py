"""The mixed-integer corridor model, written once as data.

Each hop h (x_h -> x_{h+1}, h = 0..N, x_0 = g, x_{N+1} = t) is assigned one convex free
region r; both endpoints lie in r, so the whole segment is free of buildings. The longest
hop D is an epigraph variable: since capacity falls with distance, minimising D maximises
the bottleneck capacity. D <= r_max is the range constraint; the regions carry altitude,
workspace and building clearance.

    minimise    D
    subject to  sum_r y[h, r] = 1                          (one region per hop)
                A_r x_h <= b_r, A_r x_{h+1} <= b_r  if y[h, r] = 1
                ||x_{h+1} - x_h|| <= D <= r_max
                y[h, r] <= sum_{s ~ r} y[h+1, s]           (consecutive regions overlap)

``CorridorProblem`` holds that model as arrays (regions, allowed assignments, endpoints,
bounds). ``to_conic_mip`` (``_conic_mip``) writes it, in big-M or convex-hull form, as one backend-neutral
mixed-integer second-order-cone program (``ConicMIP``) that every algebraic backend
translates; the graph backend reads the ``CorridorProblem`` itself. Separation between relays
is non-convex and left to the NLP polish.
"""

from __future__ import annotations

import threading
import weakref
from dataclasses import dataclass, replace

import numpy as np
from scipy.sparse import csr_matrix

from .._errors import InputError
from ..corridors._corridors import Corridors
from ..corridors._small_lp import OPTIMAL, small_lp
from ..scene._scenario import Scenario

__all__ = ["CorridorProblem", "build_corridor_problem", "geometric_order", "hop_assignment",
           "infer_assignment", "nearest_assignment", "neighbours", "overlapping_pairs", "repair_violation_m"]

# Mixed-integer backends meet constraints to about 1e-6, so their points may sit that far
# outside a region; the regions keep margin_m (0.25 m) from every building, so this is safe.
_CONTAIN_TOL = 2e-6
# A metre outside a region costs the repair this many metres of slack inside another.
_VIOLATION_WEIGHT = 1e3
# A repair step over at most this many (region, region) pairs reads the dense overlap matrix;
# a larger one only the overlapping pairs (on 1,338 regions 3.5x faster; below, the dense step
# was as fast or faster).
_DENSE_STEP = 40_000


@dataclass(frozen=True, eq=False)
class CorridorProblem:
    """The corridor model as data.

    ``A`` (R, F, 3) and ``b`` (R, F): region r = {x : A[r] x <= b[r]}. ``allowed`` (N+1, R):
    the regions hop h may use (reachability-pruned, optionally restricted near a warm chain).
    ``adjacent`` (R, R): regions that share a point. ``lo``/``hi`` (3,): relay bounds.
    ``region_lo``/``region_hi`` (R, 3): each region's bounding box.
    """

    gateway: np.ndarray
    target: np.ndarray
    n_relays: int
    A: np.ndarray
    b: np.ndarray
    adjacent: np.ndarray
    allowed: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    region_lo: np.ndarray
    region_hi: np.ndarray
    r_max: float
    restriction: str = "none"

    @property
    def n_hops(self) -> int:
        return self.n_relays + 1

    @property
    def n_regions(self) -> int:
        return int(self.A.shape[0])

    @property
    def n_assignments(self) -> int:
        return int(self.allowed.sum())

    def empty_hops(self) -> list[int]:
        return [int(h) for h in np.flatnonzero(~self.allowed.any(axis=1))]

    def with_allowed(self, allowed: np.ndarray, restriction: str) -> "CorridorProblem":
        return replace(self, allowed=np.asarray(allowed, dtype=bool) & self.allowed, restriction=restriction)

    def restrict_near(self, corridors: Corridors, chain: np.ndarray, window: int = 1,
                      rings: int = 0) -> "CorridorProblem":
        """Only the regions near a chain: hop h may use the regions that hops h - window ..
        h + window of the chain pass through or end in (so hops can slide along the chain's
        route), grown ``rings`` steps in the overlap graph (so the route itself can shift)."""
        chain = np.asarray(chain, dtype=float)
        touched = corridors.touching_mask(chain[:-1], chain[1:])          # (N+1, R)
        inside = corridors.contains(chain, tol=_CONTAIN_TOL)              # (N+2, R)
        own = touched | inside[:-1] | inside[1:]
        near = np.zeros_like(self.allowed)
        for h in range(self.n_hops):
            near[h] = own[max(h - window, 0):h + window + 1].any(axis=0)
        adj = neighbours(self)
        for _ in range(rings):
            near = near | ((adj @ near.T.astype(np.int32)).T > 0)     # the overlap graph is symmetric
        return self.with_allowed(near, f"near a chain: window {window}, {rings} ring(s)")

    def fix_assignment(self, assignment) -> "CorridorProblem":
        assignment = np.asarray(assignment, dtype=int)
        if assignment.shape != (self.n_hops,):
            raise InputError("assignment", assignment.tolist(), f"needs one region per hop ({self.n_hops})")
        fixed = np.zeros_like(self.allowed)
        fixed[np.arange(self.n_hops), assignment] = True
        return self.with_allowed(fixed, "fixed assignment")

    def region_halfspaces(self, assignment) -> tuple[np.ndarray, np.ndarray]:
        """(A, b) of the assigned regions, shapes (N+1, F, 3) and (N+1, F)."""
        assignment = np.asarray(assignment, dtype=int)
        return self.A[assignment], self.b[assignment]


def build_corridor_problem(scenario: Scenario, corridors: Corridors) -> CorridorProblem:
    """The full (unrestricted) model, with every assignment pruned that no chain of
    hops of at most r_max could use: hop h starts h hops from g and ends N - h hops from t."""
    g, t, n = scenario.gateway, scenario.target, scenario.relays
    ws = scenario.workspace
    lo = np.array([ws.min[0], ws.min[1], ws.z_min])
    hi = np.array([ws.max[0], ws.max[1], ws.z_max])
    if corridors.lo is not None:
        region_lo, region_hi = corridors.lo, corridors.hi
    else:
        region_lo, region_hi = _cached_polytope_bounds(corridors, lo, hi)
    d_g = _box_distance(g, region_lo, region_hi)
    d_t = _box_distance(t, region_lo, region_hi)
    hops = np.arange(n + 1)[:, None]
    slack = 1e-9 + scenario.r_max * 1e-9
    allowed = (d_g[None, :] <= hops * scenario.r_max + slack) & (d_t[None, :] <= (n - hops) * scenario.r_max + slack)
    # The first and last hops must contain the fixed endpoints themselves.
    allowed[0] &= corridors.contains(g[None], tol=_CONTAIN_TOL)[0]
    allowed[n] &= corridors.contains(t[None], tol=_CONTAIN_TOL)[0]
    return CorridorProblem(
        gateway=g, target=t, n_relays=n, A=corridors.A, b=corridors.b, adjacent=corridors.adjacent,
        allowed=allowed, lo=lo, hi=hi, region_lo=region_lo, region_hi=region_hi, r_max=float(scenario.r_max),
    )


def infer_assignment(problem: CorridorProblem, chain: np.ndarray) -> np.ndarray | None:
    """For each hop, the allowed region that holds both its endpoints with the most slack;
    None when some hop has no such region (the chain's topology must then be searched)."""
    best, slack = _best_regions(problem, chain)
    if np.any(slack < -_CONTAIN_TOL):
        return None
    return best


def nearest_assignment(problem: CorridorProblem, chain: np.ndarray) -> np.ndarray:
    """The repair that lets a chain that is not yet inside the free regions (a regressed or
    planned one) be polished: for each hop an allowed region, the one that holds both its
    endpoints with the most slack or, where none holds them, the one they violate least,
    such that consecutive hops get regions that share a point. Chosen hop by hop, a repair
    can put hop h and hop h + 1 in regions that do not meet: no relay can then stand in both,
    and the polish is infeasible by construction. So the regions
    are chosen together, by dynamic programming over the hops (Viterbi), with violation
    costing far more than slack earns; where no such sequence exists, hop by hop."""
    return _repair(problem, _hop_slack(problem, chain))


def hop_assignment(problem: CorridorProblem, chain: np.ndarray) -> tuple[np.ndarray, bool]:
    """The regions of the chain's hops (``infer_assignment``) or, where a hop lies in none (a
    regressed chain never lies exactly in the boxes), the repair (``nearest_assignment``); and
    whether it is the repair."""
    assignment = infer_assignment(problem, chain)
    if assignment is None:
        return nearest_assignment(problem, chain), True
    return assignment, False


def repair_violation_m(problem: CorridorProblem, chain: np.ndarray) -> float:
    """How far (m) the chain's hop endpoints lie outside the regions its repair assigns
    (``nearest_assignment``), summed over the hops: 0 for a chain inside its regions."""
    hop_slack = _hop_slack(problem, chain)
    slack = hop_slack[np.arange(problem.n_hops), _repair(problem, hop_slack)]
    return float(np.sum(np.maximum(-slack, 0.0)))


def _repair(problem: CorridorProblem, hop_slack: np.ndarray) -> np.ndarray:
    """``nearest_assignment`` from the chain's ``_hop_slack`` (N+1, R)."""
    best = np.argmax(hop_slack, axis=1)
    if _overlapping(problem.adjacent, best):
        return best
    cost = np.where(hop_slack >= 0, -hop_slack, -_VIOLATION_WEIGHT * hop_slack)   # inf where not allowed
    # Only each hop's allowed regions enter a step, and only their overlapping pairs (a city of
    # many boxes has thousands of regions, each overlapping a few dozen).
    adj = None if problem.n_regions ** 2 <= _DENSE_STEP else neighbours(problem)
    regions = np.flatnonzero(problem.allowed[0])
    total = cost[0, regions]
    came_from = []
    for h in range(1, problem.n_hops):
        here = np.flatnonzero(problem.allowed[h])
        if len(regions) == 0 or len(here) == 0:
            return best
        if len(regions) * len(here) <= _DENSE_STEP:
            step = total[:, None] + np.where(problem.adjacent[np.ix_(regions, here)], 0.0, np.inf)   # (from, to)
            prev = np.argmin(step, axis=0)
            reached = np.isfinite(step[prev, np.arange(len(here))])
        else:
            # the overlap graph is symmetric: pairs listed from this hop's side come by its region
            j, i, _ = overlapping_pairs(adj, here, regions, problem.n_regions, order_by_j=False)
            prev, reached = _cheapest_by_key(total[i], j, i, len(here))
        came_from.append((here, regions[prev]))        # hop h's region -> hop h-1's best
        total = np.where(reached, total[prev], np.inf) + cost[h, here]
        regions = here
    last = int(np.argmin(total))
    if not np.isfinite(total[last]):
        return best
    path = [int(regions[last])]
    for here, prev in reversed(came_from):
        path.append(int(prev[np.searchsorted(here, path[-1])]))
    return np.array(path[::-1], dtype=best.dtype)


def _cheapest_by_key(values, keys, rows, size):
    """Per key in range(size), the row of its least value (the first such row on a tie) and
    whether the key has a finite one; ``keys`` ascending, ``rows`` ascending within a key."""
    best_row = np.zeros(size, dtype=np.int64)
    reached = np.zeros(size, dtype=bool)
    if len(keys) == 0:
        return best_row, reached
    starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
    least = np.minimum.reduceat(values, starts)
    run = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(keys)]))
    first = np.flatnonzero(values == least[run])
    _, at = np.unique(run[first], return_index=True)        # the first row at the least value, per run
    best_row[keys[starts]] = rows[first[at]]
    reached[keys[starts]] = np.isfinite(least)
    return best_row, reached


def geometric_order(problem: CorridorProblem, chains, violation_weight: float, *, bounds=None,
                    bound_weight: float = 0.0, probabilities=None, surprise_weight: float = 0.0) -> np.ndarray:
    """Indices of ``chains`` ((K, N+2, 3)), most promising first: by the longest hop plus
    ``violation_weight`` times the repair violation (both m), a few ms for K chains. A chain
    that is short and nearly inside the free regions is the one the polish makes most of.
    Optionally plus ``bound_weight`` times ``bounds`` (K,) (m: each chain's assignment's cone
    bound, ``inf`` counted as 1 km) and ``surprise_weight`` times ``-log probabilities`` (K,)
    (the start's own belief in each chain)."""
    chains = np.asarray(chains, dtype=float)
    longest = np.linalg.norm(np.diff(chains, axis=1), axis=2).max(axis=1)
    violation = np.array([repair_violation_m(problem, c) for c in chains])
    score = longest + violation_weight * violation
    if bound_weight and bounds is not None:
        score = score + bound_weight * np.minimum(np.asarray(bounds, dtype=float), 1e3)
    if surprise_weight and probabilities is not None:
        score = score - surprise_weight * np.log(np.maximum(np.asarray(probabilities, dtype=float), 1e-9))
    return np.argsort(score, kind="stable")


def _overlapping(adjacent: np.ndarray, assignment: np.ndarray) -> bool:
    """Whether consecutive hops' regions share a point."""
    return bool(np.all(adjacent[assignment[:-1], assignment[1:]]))


def _hop_slack(problem: CorridorProblem, chain: np.ndarray) -> np.ndarray:
    """(N+1, R): how far inside region r both endpoints of hop h lie (min over faces; < 0:
    outside by that much; -inf where the pair is not allowed)."""
    chain = np.asarray(chain, dtype=float)
    # slack[k, r] = min_f (b[r, f] - A[r, f] . chain[k]), shape (N+2, R)
    slack = np.min(problem.b[None] - np.einsum("rfd,kd->krf", problem.A, chain), axis=2)
    hop_slack = np.minimum(slack[:-1], slack[1:])
    return np.where(problem.allowed, hop_slack, -np.inf)


def _best_regions(problem: CorridorProblem, chain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(region per hop, that region's slack per hop); slack < 0 means an endpoint lies outside."""
    hop_slack = _hop_slack(problem, chain)
    best = np.argmax(hop_slack, axis=1)
    return best, hop_slack[np.arange(problem.n_hops), best]


def _box_distance(point: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    gap = np.maximum(np.maximum(lo - point, point - hi), 0.0)
    return np.linalg.norm(gap, axis=1)


_NEIGHBOURS_CACHE: dict[int, tuple] = {}     # id(adjacency) -> (a weak reference to it, its CSR form)


def neighbours(problem: CorridorProblem) -> csr_matrix:
    """The overlap graph ``problem.adjacent`` in CSR form (a row's columns ascending), made once
    per adjacency array: every restriction of a model shares its parent's."""
    adjacent = problem.adjacent
    with _BOUNDS_LOCK:
        ref, csr = _NEIGHBOURS_CACHE.get(id(adjacent), (None, None))
        if ref is not None and ref() is adjacent:
            return csr
    csr = csr_matrix(adjacent)
    key = id(adjacent)
    with _BOUNDS_LOCK:
        _NEIGHBOURS_CACHE[key] = (weakref.ref(adjacent, lambda _, key=key: _NEIGHBOURS_CACHE.pop(key, None)), csr)
    return csr


def overlapping_pairs(adj: csr_matrix, regions_a: np.ndarray, regions_b: np.ndarray, n_regions: int, *,
                      order_by_j: bool = True):
    """The pairs of overlapping regions (a of ``regions_a``, b of ``regions_b``, both ascending)
    as local indices (i, j), i ascending and j ascending within each i, and by_j, their order by
    j (stable; None unless ``order_by_j``). ``adj``: the overlap graph in CSR form
    (``neighbours``)."""
    position = np.full(n_regions, -1)
    position[regions_b] = np.arange(len(regions_b))
    first, count = adj.indptr[regions_a], np.diff(adj.indptr)[regions_a]
    offsets = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + np.repeat(first, count)
    i = np.repeat(np.arange(len(regions_a)), count)
    j = position[adj.indices[offsets]]
    i, j = i[j >= 0], j[j >= 0]
    return i, j, np.argsort(j, kind="stable") if order_by_j else None


_BOUNDS_CACHE: "weakref.WeakKeyDictionary[Corridors, dict]" = weakref.WeakKeyDictionary()
_BOUNDS_LOCK = threading.Lock()     # solves of one map may run in several threads


def _cached_polytope_bounds(corridors: Corridors, lo: np.ndarray, hi: np.ndarray):
    """``_polytope_bounds`` once per (corridors, relay bounds): the corridors are cached per
    scenario, so every later solve of the map reuses the 6 R linear programs."""
    key = (tuple(lo), tuple(hi))
    with _BOUNDS_LOCK:
        per = _BOUNDS_CACHE.setdefault(corridors, {})
        if key in per:
            return per[key]
    bounds = _polytope_bounds(corridors.A, corridors.b, lo, hi)
    with _BOUNDS_LOCK:
        return per.setdefault(key, bounds)


def _polytope_bounds(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Bounding boxes of polytope regions by six LPs each (inside the relay bounds)."""
    R = A.shape[0]
    region_lo = np.tile(lo, (R, 1)).astype(float)
    region_hi = np.tile(hi, (R, 1)).astype(float)
    for r in range(R):
        for d in range(3):
            for sign, out in ((1.0, region_lo), (-1.0, region_hi)):
                cost = np.zeros(3)
                cost[d] = sign
                status, x = small_lp(cost, A[r], b[r], lo, hi)
                if status == OPTIMAL:
                    out[r, d] = x[d]
    return region_lo, region_hi
