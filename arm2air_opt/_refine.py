"""The feasibility-first refinement pipeline and the public ``solve()``.

Methods (by name):

- ``arm2air``: the paper's refinement (Algorithm 1, lines 7-10). Candidates from the warm
  start (every proposal of a start that gives several, in ``proposal_order``), the prior, a
  blend of the two, the coarse grid route, laterally displaced samples and overfly samples
  (the top proposal at the corridor's ceiling, over the roofs just below it); each candidate's
  hops are assigned the free regions that already hold them (or, where a hop lies in none, the
  regions the hops violate least that meet from hop to hop, ``nearest_assignment``) and
  polished by the NLP from the optimum of the assignment's cone program (``_assignment_bound``:
  the shortest longest hop with those regions), unless that bound shows the polish cannot
  beat the best chain so far or cannot be feasible; hard constraints decide before the
  objective. The quality gate stops at the first chain good enough: its bottleneck capacity
  within ``quality_slack`` of the capacity at a certified lower bound on the longest hop (the
  straight-line bound, or the detour bound around buildings too tall to overfly, see
  ``_detour_bound``, both valid for every verified chain; or, valid for the corridor model's
  chains, the region-graph bound, ``_region_graph_bound``, a few milliseconds for each chain
  that is the best so far, and the corridor model's convex relaxation, ``_relaxation_bound``,
  solved once every proposal is polished and again after each topology step that gains), or within
  ``learned_slack`` of the capacity at the warm start's own estimate of the optimum (learned,
  uncertified, and only once every proposal is polished; ``solver["gate"]`` says which).
  When no candidate passes, even after endpoint adjustment of the best one, a topology
  search solves the corridor model restricted to regions near the best chain, the caller's
  prior and the coarse grid route (their own regions and one ring of neighbours), for a
  longest hop at least ``_MIN_GAIN`` shorter than the best chain's (a cutoff: where there is
  none the backend proves it from its bound instead of finding the neighbourhood's best), then
  endpoint adjustment re-assigns each hop to the region that now holds it with the most
  room and polishes again while that helps (a chain that passed before any search, only where
  its certified share of the optimum is below ``adjust_below_share``).
- ``micp``: the corridor model cold, with a named backend (default ``scip``, exact), then
  the same NLP polish on its assignment. Its solver statistics carry the certified optimum.
- ``nlp``: IPOPT once from the given chain alone, each hop held in the region that best
  fits it.

Every returned chain goes through the exact verifier; a chain that fails it is never
reported feasible.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from ._assignment_bound import AssignmentBound, assignment_bound
from ._coarse import coarse_chain
from ._context import Candidate, RefineOptions, SolveContext, better
from ._corridor_model import CorridorProblem, geometric_order, hop_assignment, infer_assignment
from ._corridors import Corridors
from ._detour_bound import detour_bound
from ._errors import DeadlineExceeded, InputError, within
from ._methods import get_method, register_method
from ._isolate import prestart
from ._mi_backends import BACKENDS, CUTOFF_BACKENDS, EXACT_BACKENDS
from ._region_graph_bound import RegionGraphBound, RegionGraphChecks
from ._relaxation_bound import RelaxationBound, reach_pruned, relaxation_bound
from ._result import Result, Status
from ._scenario import Scenario
from ._validate import check_time_limit
from ._metrics import as_chain, straight_line_bound
from ._warmstart import ChainStart, Proposals, WarmStart

__all__ = ["proposal_order", "solve"]

_MIN_GAIN = 0.005          # a topology step that shortens the longest hop by less ends the search
# Overfly candidates fly this far below the corridor's ceiling (inside the free slabs over the
# roofs just below it) and are displaced sideways in steps of this share of the span.
_OVERFLY_BELOW_CEILING_M = 0.3
_OVERFLY_STEP = 0.06
# A quick region-graph check (for each chain that is the best so far) sweeps this often; a
# deep one (once every proposal is polished, and before a topology search) as often as
# ``RefineOptions.region_graph_sweeps`` allows, going on from the quick one.
_QUICK_SWEEPS = 2
# Share of micp's time limit kept for the polish of the backend's solution (at most 1 s). On the
# 10-relay reproducer at a 4 s limit the SCIP child ran about 0.2 s past its own limit and the
# NLP's build and polish took 0.14 s: a 5 % reserve still ended in "ran out during the NLP".
_POLISH_RESERVE = 0.1
_POLISH_RESERVE_MAX_S = 1.0


def solve(scenario: Scenario, *, prior=None, warm_start: WarmStart | None = None, method: str = "arm2air",
          backend: str | None = None, time_limit: float = 30.0, options: RefineOptions | None = None,
          corridors: Corridors | None = None, rng: np.random.Generator | int | None = None,
          method_options: dict | None = None) -> Result:
    """Place the relay chain of ``scenario`` with the method ``method`` (see ``methods()``)
    and return a verified ``Result``.

    ``warm_start``: an object with ``propose(scenario) -> (N, 3)``, or a chain ((N, 3) relays
    or the (N+2, 3) chain) to start from (default: the best start available, see
    ``default_warm_start``). ``prior``: the structural prior X0 of the
    movement term, (N, 3) relays or (N+2, 3) chain (default: with ``arm2air`` each candidate's
    own start, so that a hypothesis is refined near itself; otherwise the warm start). ``backend``:
    the mixed-integer backend of ``micp`` (default ``scip``) and of the topology search.
    ``time_limit`` in seconds bounds the whole call. ``rng``: a ``numpy.random.Generator``
    or a seed for the methods that sample (default seed 0, so every call is repeatable).
    ``method_options``: settings of the chosen method (see its documentation).
    """
    if not isinstance(scenario, Scenario):
        raise InputError("scenario", type(scenario).__name__, "must be a Scenario")
    spec = get_method(method)
    if isinstance(warm_start, (np.ndarray, list, tuple)):
        with within("warm_start"):
            warm_start = ChainStart(as_chain(scenario, warm_start), name="given chain")
    if backend is not None and backend not in BACKENDS:
        raise InputError("backend", backend, f"must be one of {list(BACKENDS)}")
    time_limit = check_time_limit(time_limit)
    if method_options is not None and not isinstance(method_options, dict):
        raise InputError("method_options", method_options, "must be a dict")
    if rng is not None and not isinstance(rng, np.random.Generator):
        if isinstance(rng, bool) or not isinstance(rng, (int, np.integer)):
            raise InputError("rng", rng, "must be a numpy.random.Generator or an integer seed")
        rng = np.random.default_rng(int(rng))
    options = options or RefineOptions()
    if not isinstance(options, RefineOptions):
        raise InputError("options", type(options).__name__, "must be a RefineOptions")
    if backend is not None and method == "arm2air":
        options = replace(options, topology_backend=backend)

    ctx = SolveContext(scenario, method=method, time_limit=time_limit, options=options, backend=backend,
                       warm_start=warm_start, prior=prior, rng=rng, method_options=method_options,
                       corridors=corridors)
    span = float(np.linalg.norm(scenario.target - scenario.gateway))
    reach = scenario.n_hops * scenario.r_max
    if span > reach * (1 + 1e-12):
        return ctx.result(None, fail_status=Status.INFEASIBLE,
                          message=f"the target is {span:.3f} m from the gateway, beyond {scenario.n_hops} hops "
                                  f"of r_max = {scenario.r_max:g} m ({reach:.3f} m)")
    try:
        return spec.fn(ctx)
    except DeadlineExceeded as exc:     # a stage that cannot stop part-way (corridors) ran out
        ctx.out_of_time(exc.stage)
        return ctx.result(None, fail_status=Status.TIMEOUT)


def _no_region_result(ctx: SolveContext) -> Result | None:
    """INFEASIBLE when some hop has no free region within reach: no chain of the corridor
    model exists, whatever the method."""
    empty = ctx.problem.empty_hops()
    if not empty:
        return None
    return ctx.result(None, fail_status=Status.INFEASIBLE,
                      message=f"no free region is within reach of hop(s) {empty} (clearance {ctx.scenario.clearance_m:g} m)")


# --------------------------------------------------------------------------------------
# The methods of this package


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


class _Gate:
    """When a chain is good enough to skip the topology search: its bottleneck capacity within
    ``slack`` of the capacity at a certified lower bound on the optimum's longest hop (the
    straight-line bound, then the detour bound, computed once when first needed, then the
    region-graph bound, once per longest hop (and ``firm_up`` before the adjustment), then the
    corridor model's convex relaxation, once per longest hop, when the caller allows the costly
    checks), or within ``learned_slack`` of the capacity at the warm start's estimate of the
    optimum (learned, uncertified; ``None``: never trusted; the caller says when it may decide).
    A certified pass therefore guarantees a bottleneck of at least ``1 - slack`` of the
    optimum's: of every verified chain by the first two bounds, of the corridor model's chains
    (the optimum ``micp`` certifies) by the last two."""

    def __init__(self, scenario: Scenario, estimate_m: float | None, slack: float, learned_slack: float | None,
                 detour: Callable[[float], float] | None,
                 relaxation: Callable[[float], RelaxationBound] | None = None,
                 region_graph: Callable[[float, int], RegionGraphBound] | None = None,
                 graph_sweeps: tuple[int, int] = (_QUICK_SWEEPS, _QUICK_SWEEPS)):
        self.straight_line_m = straight_line_bound(scenario)
        self.estimate_m = estimate_m
        self.slack = slack
        self.learned_slack = learned_slack
        self._channel = scenario.channel
        self._detour = detour           # reference longest hop -> bound; None: not used
        self.detour_m: float | None = None
        self._region_graph = region_graph   # (threshold, sweeps) -> RegionGraphBound; None: not used
        self._graph_checks: dict[float, RegionGraphBound] = {}  # by threshold
        self._graph_sweeps = graph_sweeps   # (a quick check, a deep one)
        self._relaxation = relaxation   # threshold -> RelaxationBound; None: not used
        self._relaxed: dict[float, RelaxationBound] = {}    # by the longest hop it was asked for
        self.decided: str | None = None                     # the bound of the last pass

    @property
    def region_graph_m(self) -> float | None:
        """The largest threshold the region graph certified (None: none)."""
        return max((c.threshold_m for c in self._graph_checks.values() if c.certified), default=None)

    @property
    def relaxation_m(self) -> float | None:
        """The largest threshold a relaxation certified (None: none)."""
        return max((c.threshold_m for c in self._relaxed.values() if c.certified), default=None)

    @property
    def relaxation_tried(self) -> bool:
        return bool(self._relaxed)

    @property
    def certified_m(self) -> float:
        return max(self.straight_line_m, self.detour_m or 0.0, self.region_graph_m or 0.0, self.relaxation_m or 0.0)

    def certified_share(self, cand: Candidate | None) -> float:
        """The bottleneck of ``cand`` over the capacity at the certified bound: at least its share
        of the optimum's (0 for no feasible chain). At most 1 where ``cand`` is a chain the bound
        holds for (any verified chain; a chain of the corridor model for the last two bounds)."""
        if cand is None or not cand.feasible:
            return 0.0
        capacity = self._channel.capacity_bps
        return float(capacity(cand.metrics.d_max_m) / capacity(self.certified_m))

    def _within(self, d: float, bound_m: float, slack: float) -> bool:
        capacity = self._channel.capacity_bps
        return float(capacity(d)) >= (1 - slack) * float(capacity(bound_m))

    def _threshold(self, d: float, slack: float | None = None) -> float:
        """The shortest lower bound on the optimum's longest hop that lets a chain with
        longest hop ``d`` pass at ``slack`` (default: the gate's): its capacity there is that of
        ``d`` over (1 - slack)."""
        slack = self.slack if slack is None else slack
        exact = self._channel.range_for_rate_m(float(self._channel.capacity_bps(d)) / (1 - slack))
        return min(d, exact * (1 + 1e-9))       # a hair above, so that d passes at T despite rounding

    def _check_region_graph(self, d: float, slack: float, deep: bool) -> None:
        """The region-graph bound at the threshold that would hold a chain with longest hop ``d``
        within ``slack`` of the optimum's capacity (a quick check, few sweeps, or a deep one:
        a quick check that missed goes on), unless what is known settles it already."""
        if self._region_graph is None:
            return
        sweeps = self._graph_sweeps[1 if deep else 0]
        threshold = self._threshold(d, slack)
        if self.region_graph_m is not None and threshold <= self.region_graph_m:
            return              # certified already
        # Not certified at T0 after as many sweeps (or settled): not at any T >= T0 either (its
        # boxes only grow with T), nor, as good as surely, at one a hair below.
        if any(not c.certified and (c.settled or c.sweeps >= sweeps) and threshold >= c.threshold_m * (1 - 1e-4)
               for c in self._graph_checks.values()):
            return
        self._graph_checks[threshold] = self._region_graph(threshold, sweeps)

    def firm_up(self, cand: Candidate | None, share: float) -> None:
        """Before the endpoint adjustment is decided for a chain that passed: where its certified
        share is below ``share``, whether the region graph holds it that close (a few ms, where
        the adjustment costs a polish)."""
        if cand is not None and cand.feasible and self.certified_share(cand) < share:
            self._check_region_graph(cand.metrics.d_max_m, 1 - share, deep=False)

    def passed_by(self, cand: Candidate | None, *, learned: bool = True, costly: bool = True,
                  deep: bool | None = None) -> str | None:
        """Which bound lets ``cand`` skip the topology search (None: none). ``learned``:
        whether the estimate may decide yet; ``costly``: whether the relaxation may be solved
        (5-20 ms) for a longest hop not yet checked; ``deep`` (default: ``costly``): whether the
        region graph sweeps to the end, rather than a quick check. The last pass is remembered
        (``decided``): the final endpoint adjustment may trade a hair of longest hop for a
        better objective, and the record then still says what stopped the search."""
        label = self._passing(cand, learned, costly, costly if deep is None else deep)
        if label is not None:
            self.decided = label
        return label

    def _passing(self, cand: Candidate | None, learned: bool, costly: bool, deep: bool) -> str | None:
        if cand is None or not cand.feasible:
            return None
        d = cand.metrics.d_max_m
        if self._within(d, self.straight_line_m, self.slack):
            return "straight-line bound (certified)"
        if self._detour is not None and self.detour_m is None:
            # valid for the optimum because d is a verified chain's longest hop
            self.detour_m = self._detour(d)
        if self.detour_m is not None and self._within(d, self.detour_m, self.slack):
            return "detour bound (certified)"
        self._check_region_graph(d, self.slack, deep)
        if self.region_graph_m is not None and self._within(d, self.region_graph_m, self.slack):
            return "region-graph bound (certified for the corridor model)"
        if self.relaxation_m is not None and self._within(d, self.relaxation_m, self.slack):
            return "relaxation bound (certified for the corridor model)"
        if costly and self._relaxation is not None and d not in self._relaxed:
            threshold = self._threshold(d)
            # A relaxation that had a point below T0 has one below every T >= T0 (its pruning
            # only loosens), so such a threshold need not be tried again, nor one a hair below.
            if not any(not c.certified and c.relaxed_m is not None and threshold >= c.threshold_m * (1 - 1e-4)
                       for c in self._relaxed.values()):
                check = self._relaxed[d] = self._relaxation(threshold)
                if check.certified and self._within(d, self.relaxation_m, self.slack):
                    return "relaxation bound (certified for the corridor model)"
        if learned and self.estimate_m is not None and self.learned_slack is not None \
                and self._within(d, max(self.estimate_m, self.certified_m), self.learned_slack):
            return "learned estimate (uncertified)"
        return None

    def record(self, solver: dict, best: Candidate | None) -> None:
        passed = self.passed_by(best, costly=False) or self.decided
        solver["bound_m"] = {"straight_line": self.straight_line_m, "detour": self.detour_m,
                             "region_graph": self.region_graph_m, "relaxation": self.relaxation_m}
        feasible = best is not None and best.feasible
        d = best.metrics.d_max_m if feasible else None
        solver["gap_to_straight_line_bound"] = d / self.straight_line_m - 1.0 if feasible else None
        solver["gap_to_certified_bound"] = d / self.certified_m - 1.0 if feasible else None
        # the bottleneck is at least this share of the optimum's (certified)
        solver["certified_capacity_share"] = self.certified_share(best) if feasible else None
        solver["region_graph_checks"] = [{"threshold_m": c.threshold_m, "certified": c.certified,
                                          "emptied_hop": c.emptied_hop, "sweeps": c.sweeps}
                                         for c in self._graph_checks.values()]
        solver["relaxation_checks"] = [{"threshold_m": c.threshold_m, "certified": c.certified, "reason": c.reason,
                                        "relaxed_m": c.relaxed_m} for c in self._relaxed.values()]
        solver["gate"] = {"passed_by": passed, "learned_estimate_m": self.estimate_m,
                          "gap_to_learned_estimate": d / self.estimate_m - 1.0 if feasible and self.estimate_m else None}


def arm2air(ctx: SolveContext) -> Result:
    """The paper's refinement: warm-started candidates, polish, topology search when short."""
    opts = ctx.options
    if opts.topology_steps and opts.topology_backend in EXACT_BACKENDS:
        # A topology search may follow: the helper process that runs it starts now (once per
        # process), so that its imports overlap the corridors and the candidates.
        prestart()
    if (fail := _no_region_result(ctx)) is not None:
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
    ctx.solver["prior"] = "given" if given is not None else "each candidate's own start"

    def detour(reference_m: float) -> float:
        with ctx.timed("detour_bound"):
            return detour_bound(ctx.scenario, reference_m)

    def relaxation(threshold_m: float) -> RelaxationBound:
        with ctx.timed("relaxation_bound"):
            return relaxation_bound(ctx.problem, threshold_m)

    graph_checks = RegionGraphChecks(ctx.problem)

    def region_graph(threshold_m: float, sweeps: int) -> RegionGraphBound:
        with ctx.timed("region_graph_bound"):
            return graph_checks.check(threshold_m, sweeps=sweeps)

    gate = _Gate(ctx.scenario, proposals.longest_hop_estimate_m, opts.quality_slack, opts.learned_slack,
                 detour if opts.detour_bound else None, relaxation if opts.relaxation_bound else None,
                 region_graph if opts.region_graph_bound else None,
                 (min(_QUICK_SWEEPS, opts.region_graph_sweeps), opts.region_graph_sweeps))
    best = None
    tried = repaired = 0
    routed: list = []

    def route() -> np.ndarray | None:
        """The coarse grid route's relays, computed once (it costs about 20 ms)."""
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
            # From the cone program's chain (half the IPOPT iterations), the movement measured
            # from the candidate's own.
            start = relays if bound.relays is None else bound.relays
            best = better(best, ctx.polish(label, start, given if given is not None else relays, assignment))
        # A certified bound may stop at any candidate; the estimate only once every hypothesis
        # (they come first) is polished or shown unable to beat the best: an estimate above the
        # optimum would pass the first fair one (val/000: a top-1 hypothesis 3 % short passed
        # while hypothesis 2 polished to the optimum). The relaxation is solved then too, and
        # not for the later candidates: they seldom gain, and each relaxation costs 5-20 ms;
        # the region graph's check goes deep then (a quick one, for each best, took 1-10 ms on
        # the test maps' search maps).
        if gate.passed_by(best, learned=tried >= len(proposals.relays), costly=tried == len(proposals.relays)):
            break
    ctx.solver["candidates_polished"] = tried - screen.skipped
    ctx.solver["candidates_screened_out"] = screen.skipped
    ctx.solver["candidates_repaired"] = repaired
    ctx.solver["topology_search"] = False
    if not gate.passed_by(best, costly=False):
        best = _adjust(ctx, best, screen)      # a few polishes, where a search costs seconds
    # Not the relaxation again here: solved again for a chain a little better than the one it
    # missed for, it passed on none of the 3 validation maps where that happened (20-130 ms
    # each); after a topology step that gains it may pass (5 of the 9 maps searched there).
    # It is solved here only where no hypothesis gave a feasible chain to solve it for.
    if not gate.passed_by(best, costly=not gate.relaxation_tried, deep=True) and not ctx.out_of_time("candidates"):
        ctx.solver["topology_search"] = True
        # Near the best chain (else the warm start) and the caller's prior, if any. Not the
        # warm start besides: it is one of the candidates the best chain already stands for
        # (validation split: the same 30/30 within 1 % without it).
        bases = [best.chain] if best is not None and best.feasible else [ctx.chain(warm)]
        if given is not None:
            bases.append(ctx.chain(given))
        # A route of its own, from the free-space grid, so that a warm start on the wrong
        # side of a block does not confine the search to that side.
        if (relays := route()) is not None:
            bases.append(ctx.chain(relays))
        for window, rings in opts.topology_steps:
            if ctx.out_of_time("topology search"):
                break
            allowed = np.zeros_like(ctx.problem.allowed)
            for base in bases:
                allowed |= ctx.problem.restrict_near(ctx.corridors, base, window, rings).allowed
            sub = ctx.problem.with_allowed(allowed, f"near prior/best: window {window}, {rings} ring(s)")
            options = dict(opts.topology_backend_options)
            if best is not None and best.feasible and opts.topology_backend in CUTOFF_BACKENDS:
                # Only a topology that would gain is of interest: where none exists the MILP
                # says so from its bound, without searching for the best one (Delft: 0.8 s).
                # Its hops are then no longer than the cutoff, and that prunes regions too.
                options["cutoff"] = (1 - _MIN_GAIN) * best.metrics.d_max_m
                sub = reach_pruned(sub, options["cutoff"])
            sol = ctx.mi(sub, opts.topology_backend, options=options, compact=opts.topology_compact)
            if sol.relays is None:
                continue
            if (bound := screen.worth_polishing(sol.assignment, best)) is None:
                break           # the neighbourhood's optimum is a topology already polished, or no better
            label = f"topology search (window {window}, {rings} ring)"
            found = ctx.polish(label, sol.relays if bound.relays is None else bound.relays,
                               given if given is not None else sol.relays, sol.assignment)
            gained = best is None or not best.feasible or (
                found.feasible and found.metrics.d_max_m < (1 - _MIN_GAIN) * best.metrics.d_max_m)
            best = better(best, found)
            if gate.passed_by(best) or not gained:
                break           # good enough, or the neighbourhood holds nothing better
    if not ctx.solver["topology_search"]:
        gate.firm_up(best, opts.adjust_below_share)
    if ctx.solver["topology_search"] or gate.certified_share(best) < opts.adjust_below_share:
        best = _adjust(ctx, best, screen)
    if best is not None:
        ctx.solver["winner"] = best.label
        gate.record(ctx.solver, best)
    return ctx.result(best)


class _Screen:
    """Which assignments are worth a polish, judged by their cone bound (``_assignment_bound``,
    a few ms against 50-300 ms for a polish): not one polished already, nor one with which no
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
    ties); ``solver["proposal_order"]`` lists their indices in the start's rank."""
    if ctx.options.rank_violation_weight is None or len(proposals.relays) < 2:
        return proposals
    order = proposal_order(ctx.problem, [ctx.chain(r) for r in proposals.relays], proposals.probabilities,
                           ctx.options, bound_of=screen.bound)
    ctx.solver["proposal_order"] = [int(i) for i in order]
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
                          best.prior if best.prior is not None else best.relays, assignment)
        if better(best, cand) is best:
            break
        best = cand
    return best


def micp(ctx: SolveContext) -> Result:
    """The corridor model cold with a mixed-integer backend (default scip: the certified
    optimum), then the NLP polish on its assignment."""
    backend = ctx.backend or "scip"
    if backend in EXACT_BACKENDS:
        prestart()            # the backends' child process starts while the corridors are built
    if (fail := _no_region_result(ctx)) is not None:
        return fail
    prior = ctx.prior_relays
    if prior is None and ctx.has_warm_start:
        prior = ctx.warm_relays()
    # The backend leaves a share of the budget to the polish: at a time-out its incumbent
    # (which knows no pairwise separation) is then polished into a chain, not refused.
    reserve = min(_POLISH_RESERVE * ctx.time_limit, _POLISH_RESERVE_MAX_S)
    sol = ctx.mi(ctx.problem, backend, time_limit=ctx.left() - reserve)
    ctx.solver["backend"] = backend
    ctx.solver["certified"] = sol.status is Status.OPTIMAL and backend != "gcs"
    if sol.objective is not None:
        ctx.solver["mi_longest_hop_m"] = sol.objective
        ctx.solver["mi_bottleneck_bps"] = float(ctx.scenario.channel.capacity_bps(sol.objective))
    if sol.bound is not None:
        ctx.solver["mi_bound_m"] = sol.bound
    if sol.relays is None:
        return ctx.result(None, fail_status=sol.status, message=f"{backend}: {sol.message}")
    prior = sol.relays if prior is None else prior
    raw = ctx.verify(f"{backend} solution", sol.relays, prior, sol.assignment)
    best = better(raw, ctx.polish(f"{backend} + polish", sol.relays, prior, sol.assignment))
    ok = Status.OPTIMAL if sol.status is Status.OPTIMAL else Status.FEASIBLE
    fail = sol.status if sol.status is not Status.OPTIMAL else Status.FAILED
    return ctx.result(best, status_if_ok=ok, fail_status=fail, message=f"{backend}: {sol.message}; kept {best.label}")


def nlp(ctx: SolveContext) -> Result:
    """IPOPT once from the given chain, each hop held in the region that best fits it."""
    if (fail := _no_region_result(ctx)) is not None:
        return fail
    if ctx.out_of_time("the warm start"):
        return ctx.result(None)
    start = ctx.warm_relays()
    prior = ctx.prior_relays if ctx.prior_relays is not None else start
    cand = ctx.polish("IPOPT from the given chain", start, prior)
    fail = Status.INFEASIBLE if cand.nlp is not None and cand.nlp.status is Status.INFEASIBLE else Status.FAILED
    return ctx.result(cand, fail_status=fail,
                      message=f"IPOPT: {cand.nlp.return_status if cand.nlp else 'n/a'}")


register_method("arm2air", arm2air)
register_method("micp", micp)
register_method("nlp", nlp)
