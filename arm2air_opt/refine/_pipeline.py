"""The ``arm2air`` method: the paper's feasibility-first refinement (Algorithm 1, lines 7-10).

1. Candidates (``_candidates``): the warm start's proposals (every proposal of a start that
   gives several, in ``proposal_order``), the prior and its blend with the top proposal, the
   coarse grid route, laterally displaced chains and overfly chains (the top proposal at the
   corridor's ceiling, over the roofs just below it).
2. Assignment and screen: each candidate's hops get the free regions that already hold them
   (where a hop lies in none, the regions the hops violate least that meet from hop to hop,
   ``nearest_assignment``); the assignment's cone program (``bounds.assignment_bound``: the
   shortest longest hop with those regions) turns it away when its polish cannot beat the best
   chain so far or cannot be feasible (``_Screen``).
3. NLP polish from the cone program's chain; hard constraints decide before the objective.
4. Quality gate (``QualityGate``): stop at the first chain whose bottleneck capacity is within
   ``quality_slack`` of the capacity at a certified lower bound on the longest hop (the
   straight-line and detour bounds, valid for every verified chain; the region-graph bound and
   the convex relaxation, valid for the corridor model's chains), or within ``learned_slack``
   of the capacity at the warm start's uncertified estimate of the optimum (only once every
   proposal is polished); ``Result.solver.gate`` says which bound passed it.
5. Endpoint adjustment (``_adjust``), when no candidate passes: re-assign each hop to the
   region that now holds it with the most room and polish again while that helps.
6. Topology search, when still none passes: the corridor model restricted to the regions near
   the best chain, the caller's prior and the coarse grid route (``topology_steps``; by default
   their own regions and one ring of neighbours), for a longest hop at least ``_MIN_GAIN``
   shorter than the best chain's, each MILP within ``topology_gain_limit_s`` and none on a model
   too large to search within seconds; without a feasible chain, widened up to the whole model
   while time remains (``_topology_search``).
7. The free-hop refinement (``_free_hops``): hops leave their single regions, each held in a
   free polytope grown around it, while the bottleneck rises. It takes the place of the last
   endpoint adjustment; with ``free_hop_rounds=0`` the chain is adjusted instead (after a
   search, or where its certified share of the optimum is below ``adjust_below_share``).

The status is ``optimal`` only where a verifier bound closes the gap (``_certify``).
Every returned chain goes through the exact verifier; a chain that fails it is never
reported feasible.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ..bounds._assignment import AssignmentBound, assignment_bound
from ..bounds._detour import detour_bound
from ..bounds._region_graph import RegionGraphBound, RegionGraphChecks
from ..bounds._relaxation import RelaxationBound, reach_pruned, relaxation_bound
from ..model._corridor_model import CorridorProblem, geometric_order, hop_assignment, infer_assignment
from ..model._isolate import prestart
from ..model.backends import CUTOFF_BACKENDS, EXACT_BACKENDS
from ..scene._result import Result, Status
from ..scene._scenario import Scenario
from ._certify import certify
from ._coarse import coarse_chain
from ._context import Candidate, SolveContext, better
from ._gate import QUICK_SWEEPS, QualityGate
from ._options import RefineOptions
from ._warmstart import Proposals

__all__ = ["arm2air", "proposal_order"]

_MIN_GAIN = 0.005          # a topology step that shortens the longest hop by less ends the search
# Without a feasible chain the search widens this often (window + 1, rings doubled), then takes
# the whole model.
_MAX_WIDENINGS = 3
# With a feasible chain, a restricted model of more (hop, region) pairs is not searched: HiGHS had
# not left the root after 19 s at 5,441 (a 252-building city), where the test maps' searches have
# at most a few hundred; as for the relaxation (bounds._relaxation).
_MAX_GAIN_SEARCH_PAIRS = 2_000
# Each certificate (the region graph, the relaxation) may spend at most this over the solve: a
# check takes milliseconds on the test maps and certified nothing in seconds on cities of a
# thousand regions, where the search it would spare is not run (1 s and 0.25 s gave the same
# chains there, docs/decisions.md).
_CERTIFICATE_BUDGET_S = 0.25
# Overfly candidates fly this far below the corridor's ceiling (inside the free slabs over the
# roofs just below it) and are displaced sideways in steps of this share of the span.
_OVERFLY_BELOW_CEILING_M = 0.3
_OVERFLY_STEP = 0.06


def _candidates(scn: Scenario, proposals: Proposals, prior: np.ndarray, n_lateral: int, route, n_overfly: int = 0):
    """The warm start's proposals, the prior, its blend with the top proposal, the coarse
    grid route (``route()``: relays or None; a route of the free-space grid, independent of
    the start), chains displaced sideways (sin profile, so the ends stay put) by growing
    fractions of the gateway-target span, alternating sides, and ``n_overfly`` overfly chains:
    the top proposal raised to the corridor's ceiling, not displaced, then displaced by 6 %,
    12 %, ... of the span, alternating sides (half the laterals' steps: the free slabs over
    roofs just below the ceiling are narrow)."""
    warm = proposals.relays[0]
    yield from zip(proposals.labels, proposals.relays)
    if not np.allclose(prior, warm):
        yield "prior", prior
        yield "blend 0.5", 0.5 * (warm + prior)
    if (relays := route()) is not None:
        yield "coarse grid route", relays
    axis = scn.target - scn.gateway
    side = np.array([-axis[1], axis[0], 0.0])
    norm = np.linalg.norm(side)
    if norm == 0:
        return
    side /= norm
    s = np.arange(1, scn.relays + 1) / (scn.relays + 1)
    profile = np.sin(np.pi * s)[:, None] * side[None]
    span = np.linalg.norm(axis)
    for k in range(n_lateral):
        amount = (0.12 + 0.12 * (k // 2)) * span * (1 if k % 2 == 0 else -1)
        yield f"lateral {amount:+.1f} m", warm + amount * profile
    ws = scn.workspace
    ceiling = ws.z_max - min(_OVERFLY_BELOW_CEILING_M, 0.5 * (ws.z_max - ws.z_min))
    for k in range(n_overfly):
        amount = _OVERFLY_STEP * ((k + 1) // 2) * span * (1 if k % 2 == 1 else -1)
        relays = warm + amount * profile
        relays[:, 2] = ceiling
        yield f"overfly {amount:+.1f} m", relays


def arm2air(ctx: SolveContext) -> Result:
    """The paper's refinement: warm-started candidates, polish, topology search when short."""
    opts = ctx.options
    if opts.topology_steps and opts.topology_backend in EXACT_BACKENDS:
        # A topology search may follow: the helper process that runs it starts now (once per
        # process), so that its imports overlap the corridors and the candidates.
        prestart()
    if (fail := ctx.no_region_result()) is not None:
        return fail
    if ctx.out_of_time("the warm start"):
        return ctx.result(None)
    screen = _Screen(ctx)
    proposals = _in_proposal_order(ctx, ctx.warm_proposals(), screen)
    warm = proposals.relays[0]
    # The movement term: from the caller's prior; without one, each candidate's polish is held
    # near its own start (a hypothesis on the other side of a block is not pulled back across).
    given = ctx.prior_relays
    prior = given if given is not None else warm
    ctx.record.prior = "given" if given is not None else "each candidate's own start"

    def detour(reference_m: float) -> float:
        with ctx.timed("detour_bound"):
            return detour_bound(ctx.scenario, reference_m)

    def relaxation(threshold_m: float) -> RelaxationBound:
        with ctx.timed("relaxation_bound"):
            return relaxation_bound(ctx.problem, threshold_m, _certificate_deadline(ctx, "relaxation_bound"))

    graph_checks = RegionGraphChecks(ctx.problem)

    def region_graph(threshold_m: float, sweeps: int) -> RegionGraphBound:
        with ctx.timed("region_graph_bound"):
            deadline = _certificate_deadline(ctx, "region_graph_bound")
            return graph_checks.check(threshold_m, sweeps=sweeps, deadline=deadline)

    gate = QualityGate(ctx.scenario, proposals.longest_hop_estimate_m, opts.quality_slack, opts.learned_slack,
                       detour if opts.detour_bound else None, relaxation if opts.relaxation_bound else None,
                       region_graph if opts.region_graph_bound else None,
                       (min(QUICK_SWEEPS, opts.region_graph_sweeps), opts.region_graph_sweeps))
    best = None
    tried = repaired = 0
    routed: list = []

    def route() -> np.ndarray | None:
        """The coarse grid route's relays, computed once, when first needed (a grid search)."""
        if not routed:
            chain = None
            if not ctx.out_of_time("coarse grid route"):
                with ctx.timed("coarse_route"):
                    chain = coarse_chain(ctx.scenario).chain
            routed.append(None if chain is None else chain[1:-1])
        return routed[0]

    for label, relays in _candidates(ctx.scenario, proposals, prior, opts.lateral_samples, route,
                                     opts.overfly_samples):
        if ctx.out_of_time("candidates"):
            break
        assignment, was_repaired = hop_assignment(ctx.problem, ctx.chain(relays))
        if was_repaired:
            label, repaired = label + " (repaired)", repaired + 1
        tried += 1
        bound = screen.worth_polishing(assignment, best)
        if bound is None:
            if best is None or not best.feasible:      # kept if it happens to verify
                best = better(best, ctx.verify(label + " (unpolished)", relays, relays, assignment))
        else:
            # From the cone program's chain (fewer IPOPT iterations), the movement measured from
            # the candidate's own.
            start = relays if bound.relays is None else bound.relays
            best = better(best, ctx.polish(label, start, given if given is not None else relays, assignment,
                                           near_optimum=bound.relays is not None))
        # A certified bound may stop at any candidate; the estimate only once every hypothesis
        # (they come first) is polished or shown unable to beat the best, since an estimate above
        # the optimum would pass the first fair one. The relaxation is solved then, not for the
        # later candidates (they seldom gain), and the region graph's check goes deep then.
        if gate.passed_by(best, learned=tried >= len(proposals.relays), costly=tried == len(proposals.relays)):
            break
    ctx.record.candidates_polished = tried - screen.skipped
    ctx.record.candidates_screened_out = screen.skipped
    ctx.record.candidates_repaired = repaired
    ctx.record.topology_search = False
    if not gate.passed_by(best, costly=False):
        best = _adjust(ctx, best, screen)      # a few polishes, where a search costs seconds
    # Not the relaxation again here: for a chain a little better than the one it missed for it
    # seldom passes, after a topology step that gains it may. It is solved here only where no
    # hypothesis gave a feasible chain to solve it for.
    no_chain = False        # whether the search proved that the corridor model has no chain
    if not gate.passed_by(best, costly=not gate.relaxation_tried, deep=True) and not ctx.out_of_time("candidates"):
        ctx.record.topology_search = True
        # Near the best chain (else the warm start) and the caller's prior, if any. Not the
        # warm start besides: it is one of the candidates the best chain already stands for.
        bases = [best.chain] if best is not None and best.feasible else [ctx.chain(warm)]
        if given is not None:
            bases.append(ctx.chain(given))
        # A route of its own, from the free-space grid, so that a warm start on the wrong
        # side of a block does not confine the search to that side.
        if (relays := route()) is not None:
            bases.append(ctx.chain(relays))
        best, no_chain = _topology_search(ctx, best, bases, screen, gate, given)
    if not ctx.record.topology_search:
        gate.firm_up(best, opts.adjust_below_share)
    if opts.free_hop_rounds:
        best = ctx.free_hops(best)      # moves hops across regions: the endpoint adjustment and more
    elif ctx.record.topology_search or gate.certified_share(best) < opts.adjust_below_share:
        best = _adjust(ctx, best, screen)
    proven = False
    if best is not None:
        ctx.record.winner = best.label
        gate.record(ctx.record, best)
        if best.feasible:       # the verifier's bounds the gate computed; no new work
            proven = certify(ctx.record, ctx.scenario, best.metrics.d_max_m, detour_m=gate.detour_m,
                             compute_detour=False)
    if no_chain and (best is None or not best.feasible):
        return ctx.result(best, fail_status=Status.INFEASIBLE,
                          message=f"{opts.topology_backend} proves that no chain of the corridor model exists")
    return ctx.result(best, status_if_ok=Status.OPTIMAL if proven else Status.FEASIBLE)


def _topology_steps(ctx: SolveContext):
    """The topology search's restrictions, (window, rings) or None for the whole model: the
    configured steps, then, only while no feasible chain is known (the caller stops asking
    once one is), wider ones (window + 1, rings doubled) while they still leave regions out,
    and last the whole corridor model."""
    yield from ctx.options.topology_steps
    window, rings = ctx.options.topology_steps[-1] if ctx.options.topology_steps else (1, 0)
    for _ in range(_MAX_WIDENINGS):
        window, rings = window + 1, max(2 * rings, 1)
        yield window, rings
    yield None


def _topology_search(ctx: SolveContext, best: Candidate | None, bases: list, screen: "_Screen", gate: QualityGate,
                     given: np.ndarray | None) -> tuple[Candidate | None, bool]:
    """The corridor model restricted near ``bases`` (``_topology_steps``), for a longest hop at
    least ``_MIN_GAIN`` shorter than the best chain's, each step's chain polished; while a step
    gains and nothing passes the gate. Where no feasible chain is known yet, the search widens
    step by step up to the whole model, with all the time left, so that the solve gives up only
    once the model has no chain or the time is spent. Returns the best chain and whether the
    whole model was proven to have no chain."""
    opts = ctx.options
    searched: set[bytes] = set()
    for step in _topology_steps(ctx):
        feasible = best is not None and best.feasible
        configured = step in opts.topology_steps
        if (feasible and not configured) or ctx.out_of_time("topology search"):
            break
        if step is None:
            sub = ctx.problem.with_allowed(ctx.problem.allowed, "the whole corridor model")
        else:
            window, rings = step
            allowed = np.zeros_like(ctx.problem.allowed)
            for base in bases:
                allowed |= ctx.problem.restrict_near(ctx.corridors, base, window, rings).allowed
            sub = ctx.problem.with_allowed(allowed, f"near prior/best: window {window}, {rings} ring(s)")
        key = sub.allowed.tobytes()
        if key in searched:
            continue            # a widening that adds no region
        searched.add(key)
        whole = bool(np.array_equal(sub.allowed, ctx.problem.allowed))
        options = dict(opts.topology_backend_options)
        if feasible and opts.topology_backend in CUTOFF_BACKENDS:
            # Only a topology that would gain is of interest: where none exists the MILP
            # says so from its bound, without searching for the best one.
            # Its hops are then no longer than the cutoff, and that prunes regions too.
            options["cutoff"] = (1 - _MIN_GAIN) * best.metrics.d_max_m
            sub = reach_pruned(sub, options["cutoff"])
            if sub.n_assignments > _MAX_GAIN_SEARCH_PAIRS:
                break           # too large to search for a gain within seconds
        sol = ctx.mi(sub, opts.topology_backend, time_limit=_search_limit(ctx, feasible), options=options,
                     compact=opts.topology_compact)
        if sol.relays is None:
            if whole and sol.status is Status.INFEASIBLE and not feasible:
                return best, True       # no chain in the whole model (no cutoff was asked)
            continue
        if (bound := screen.worth_polishing(sol.assignment, best)) is None:
            if feasible:
                break       # the neighbourhood's optimum is a topology already polished, or no better
            continue
        label = "topology search (" + ("whole model" if whole else f"window {step[0]}, {step[1]} ring") + ")"
        found = ctx.polish(label, sol.relays if bound.relays is None else bound.relays,
                           given if given is not None else sol.relays, sol.assignment,
                           near_optimum=bound.relays is not None)
        gained = not feasible or (
            found.feasible and found.metrics.d_max_m < (1 - _MIN_GAIN) * best.metrics.d_max_m)
        best = better(best, found)
        if gate.passed_by(best) or (feasible and not gained):
            break           # good enough, or the neighbourhood holds nothing better
    return best, False


def _certificate_deadline(ctx: SolveContext, stage: str) -> float:
    """When a certificate's check must stop (a ``perf_counter`` instant): it may spend half the
    time left (the topology search it might spare needs the rest), and no more than
    ``_CERTIFICATE_BUDGET_S`` in all its checks of the solve."""
    budget = min(0.5 * max(ctx.left(), 0.0), max(_CERTIFICATE_BUDGET_S - ctx.timings.get(stage, 0.0), 0.0))
    return time.perf_counter() + budget


def _search_limit(ctx: SolveContext, feasible: bool) -> float:
    """The time a topology-search MILP may take: what is left, less a reserve for polishing its
    chain (twice the mean polish so far, at least a tenth of what is left, at most half), and
    with a ``feasible`` chain known at most ``topology_gain_limit_s``."""
    left = ctx.left()
    polishes = ctx.record.nlp_solves or 0
    mean_polish = ctx.timings.get("nlp", 0.0) / polishes if polishes else 0.0
    limit = max(left - min(0.5 * left, max(0.1 * left, 2.0 * mean_polish)), 0.0)
    if feasible and ctx.options.topology_gain_limit_s is not None:
        limit = min(limit, ctx.options.topology_gain_limit_s)
    return limit


class _Screen:
    """Which assignments are worth a polish, judged by their cone bound (``assignment_bound``,
    far cheaper than a polish): not one polished already, nor one with which no
    chain stays within reach, nor one with which no chain is shorter in its longest hop than
    the best verified chain (its polish could not raise the bottleneck; the delay and
    movement terms weigh far less). ``skipped`` counts the assignments turned away."""

    def __init__(self, ctx: SolveContext):
        self._ctx = ctx
        self._bounds: dict[bytes, AssignmentBound] = {}
        self._polished: set[bytes] = set()
        self.skipped = 0

    def bound(self, assignment: np.ndarray) -> AssignmentBound:
        """The assignment's cone bound, computed once."""
        key = np.asarray(assignment, dtype=np.int64).tobytes()
        if key not in self._bounds:
            self._bounds[key] = self._ctx.assignment_bound(assignment)
        return self._bounds[key]

    def worth_polishing(self, assignment: np.ndarray, best: Candidate | None) -> AssignmentBound | None:
        """The assignment's bound when it is worth a polish (then counted as polished), else None."""
        key = np.asarray(assignment, dtype=np.int64).tobytes()
        bound = None if key in self._polished else self.bound(assignment)
        d = None if bound is None else bound.longest_hop_m
        if bound is None or (d is not None and (
                d > self._ctx.reach_m * (1 + 1e-7)
                or (best is not None and best.feasible and bound.cannot_beat(best.metrics.d_max_m)))):
            self.skipped += 1
            return None
        self._polished.add(key)
        return bound


def proposal_order(problem: CorridorProblem, chains, probabilities=None, options: RefineOptions | None = None, *,
                   bound_of: Callable[[np.ndarray], AssignmentBound] | None = None) -> np.ndarray:
    """Indices of ``chains`` ((K, N+2, 3)) in the order ``arm2air`` polishes a warm start's
    proposals: ``geometric_order`` with the weights of ``options`` (default ``RefineOptions()``),
    each chain's cone bound on its ``hop_assignment`` and the start's ``probabilities`` (K,) (or
    None). ``bound_of``: the bound of an assignment (default: ``assignment_bound``)."""
    options = RefineOptions() if options is None else options
    if options.rank_violation_weight is None:
        return np.arange(len(chains))
    bounds = None
    if options.rank_bound_weight:
        bound_of = bound_of or (lambda assignment: assignment_bound(problem, assignment))
        found = [bound_of(hop_assignment(problem, c)[0]).longest_hop_m for c in chains]
        bounds = [np.inf if d is None else d for d in found]
    return geometric_order(problem, chains, options.rank_violation_weight, bounds=bounds,
                           bound_weight=options.rank_bound_weight, probabilities=probabilities,
                           surprise_weight=options.rank_surprise_weight)


def _in_proposal_order(ctx: SolveContext, proposals: Proposals, screen: _Screen) -> Proposals:
    """The proposals, most promising first by ``proposal_order`` (the start's own rank breaks
    ties); ``record.proposal_order`` lists their indices in the start's rank."""
    if ctx.options.rank_violation_weight is None or len(proposals.relays) < 2:
        return proposals
    order = proposal_order(ctx.problem, [ctx.chain(r) for r in proposals.relays], proposals.probabilities,
                           ctx.options, bound_of=screen.bound)
    ctx.record.proposal_order = [int(i) for i in order]
    return replace(proposals, relays=proposals.relays[order], labels=tuple(proposals.labels[i] for i in order),
                   probabilities=None if proposals.probabilities is None else proposals.probabilities[order])


def _adjust(ctx: SolveContext, best: Candidate | None, screen: _Screen) -> Candidate | None:
    """Endpoint adjustment: re-assign each hop to the region that now holds it with the most
    room and polish again, while the assignment changes and the chain improves."""
    if best is None or not best.feasible:
        return best
    for _ in range(ctx.options.adjust_rounds):
        if ctx.out_of_time("endpoint adjustment"):
            break
        assignment = infer_assignment(ctx.problem, best.chain)
        if assignment is None or (best.assignment is not None and np.array_equal(assignment, best.assignment)):
            break
        if (bound := screen.worth_polishing(assignment, best)) is None:
            break
        cand = ctx.polish(best.label + " + adjusted", best.relays if bound.relays is None else bound.relays,
                          best.prior if best.prior is not None else best.relays, assignment,
                          near_optimum=bound.relays is not None)
        if better(best, cand) is best:
            break
        best = cand
    return best
