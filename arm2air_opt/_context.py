"""The solve context: what every method of ``solve()`` works with.

A method is a function ``method(ctx: SolveContext) -> Result``. The context holds the
scenario, its cached corridors and corridor problem, the caller's warm start and prior, a
seeded RNG, the deadline, per-stage timings and solver statistics, and the three steps that
every method shares: ``polish`` (the refinement NLP from a chain), ``verify`` (the exact
verifier) and ``result`` (the verified ``Result``). Baselines and the paper's pipeline are
written against it alike, so they get the same budget, constraints and verifier.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Iterator

import numpy as np

from ._assignment_bound import AssignmentBound, assignment_bound
from ._corridor_model import CorridorProblem, build_corridor_problem, nearest_assignment
from ._corridors import Corridors, free_space_corridors
from . import _validate as v
from ._errors import InputError, ScenarioError, within
from ._metrics import Metrics, as_chain, evaluate
from ._mi_backends import BACKENDS, CorridorSolution, solve_corridor_problem
from ._nlp import NLPSolution, NLPWeights, refinement_nlp
from ._result import Result, Status
from ._scenario import Scenario
from ._warmstart import (COLD_LOAD_ALLOWANCE_S, CoarseChainStart, Proposals, default_warm_start,
                         default_warm_start_loaded, propose_all)

if TYPE_CHECKING:
    from ._warmstart import WarmStart

__all__ = ["Candidate", "RefineOptions", "SolveContext", "better"]


@dataclass(frozen=True)
class RefineOptions:
    """Settings of the pipeline. ``quality_slack``, ``learned_slack``, ``overfly_samples``,
    ``topology_steps`` and the rank weights were selected on the validation split; the others
    were set while developing and not tuned on a split."""

    corridor_method: str = "auto"          # "boxes", "iris" or "auto"
    weights: NLPWeights = field(default_factory=NLPWeights)
    lateral_samples: int = 4               # geometrically diverse candidates
    # And chains at the corridor's ceiling, over the roofs below it (``_refine._candidates``).
    # Selected on the validation split by `python -m studies.tune_refine`: 0, 1, 3, 5 and 7 of
    # them gave 8, 8, 6, 5 and 5 topology searches, each 29/30 within 1 %.
    overfly_samples: int = 5
    # The topology search is skipped when the bottleneck capacity is at least (1 - slack) times
    # the capacity at a certified lower bound on the longest hop (so at least that share of the
    # optimum's); selected on the validation split by `python -m studies.tune_refine`: 0.01 kept
    # 30/30 within 1 % with 6 searches, 0.015 29/30 with 5, 0.02 28/30 (below the quota).
    quality_slack: float = 0.015
    # Or at least (1 - learned_slack) times the capacity at the warm start's estimate of the
    # optimum's longest hop (uncertified; None: never trust an estimate), once every hypothesis
    # of the start is polished. Selected on the validation split by `python -m studies.tune_refine`
    # with the shipped learned start: since the region-graph bound certifies the chains the
    # estimate used to pass, 0.01 and 0.02 saved no search there, so no estimate is trusted.
    learned_slack: float | None = None
    # The warm start's proposals are polished in geometric order (``geometric_order``), not in
    # the start's own rank (None: keep it): by the longest hop, plus this weight times how far
    # the repair's regions are violated (m), plus ``rank_bound_weight`` times the repaired
    # assignment's cone bound (m, ``_assignment_bound``), plus ``rank_surprise_weight`` times
    # -log of the start's probability of the proposal (where it gives one). Selected on the
    # validation split by `python -m studies.tune_rank` with the shipped learned start and the
    # certified teachers (30 of 30): top-1 relay RMSE 2.47 m there (0.3 / 0.5 / 2, selected
    # while one teacher was an uncertified incumbent: 2.57 m; the score head's rank 3.45 m;
    # the straight chain 3.08 m).
    rank_violation_weight: float | None = 0.1
    rank_bound_weight: float = 1.0
    rank_surprise_weight: float = 1.0
    # Whether the gate may use the detour bound besides the straight-line bound (both are
    # certified; the detour bound costs a few ms, once, when a chain misses the other).
    detour_bound: bool = True
    # And the region-graph bound (``_region_graph_bound``, certified for the corridor model; 1-5
    # ms, tried for every candidate that is the best so far).
    region_graph_bound: bool = True
    # Its sweeps at most (it stops earlier once a sweep leaves the boxes as they were): on the
    # 39 test maps 2, 4, 8 and 16 sweeps reached 0.978, 0.984, 0.986 and 0.987 of the
    # optimum's longest hop on the loosest map; a check that certifies nothing, at the
    # optimum, takes 5 ms at 2 sweeps and 16 ms at 8 (`python -m studies.bench_bounds`).
    region_graph_sweeps: int = 8
    # And the corridor model's convex relaxation (``_relaxation_bound``, certified; 5-20 ms,
    # tried once every proposal is polished and after each topology step that gains, before the
    # learned estimate is trusted).
    relaxation_bound: bool = True
    # Topology search: (chain-index window, overlap-graph rings) of each restriction tried,
    # in turn while each gains. One ring from the start: on the validation split the ring-less
    # first step found nothing on the maps whose optimum lies one region over, and the search
    # ended there (29/30 within 1 %, worst 96.6 %; with one ring 30/30, worst 99.5 %, no slower).
    topology_steps: tuple[tuple[int, int], ...] = ((1, 1),)
    topology_backend: str = "highs"
    # One outer-approximation round: the topology search needs the MILP's assignment, and the
    # NLP polish then meets the exact geometry; more rounds cost 3-4x the time and changed the
    # polished bottleneck on none of eight comm-holdout and planning-test maps tried.
    topology_backend_options: dict = field(default_factory=lambda: {"oa_rounds": 1})
    # The topology search's model in compact form (``to_conic_mip``): on the 13 test maps that
    # search, the solve's per-map best of two interleaved passes fell from 0.36 to 0.27 s on
    # comm-holdout 40025 and from 0.48 to 0.43 s on 40005 (HiGHS), one map rose (40011: 0.64 to
    # 0.70 s), and every chain's bottleneck stayed within 2e-6 of its own. ``micp`` keeps the
    # full form, which SCIP solves faster.
    topology_compact: bool = True
    mi_form: str = "bigm"
    adjust_rounds: int = 3
    # A chain that passed the gate before any topology search is still adjusted (one polish
    # more, about 15 ms) where its certified capacity share (its bottleneck over the capacity at
    # the certified bound) is below this: 1 adjusts every passed chain, 0 none. At 0.99 a chain
    # is left as it is only where its certificate already holds it within 1 %. On the
    # validation split (two interleaved passes) the median solve took 0.069 s with 0, 0.075 s
    # with 0.99 and 0.076 s with 1, all 30 maps within 1 % of the optimum each time; on
    # planning-test 30008, passed at a share of 0.980, 0 ended at 0.9899 of the optimum.
    adjust_below_share: float = 0.99

    def __post_init__(self) -> None:
        if self.topology_backend not in BACKENDS:
            raise InputError("topology_backend", self.topology_backend, f"must be one of {list(BACKENDS)}")
        for name in ("detour_bound", "region_graph_bound", "relaxation_bound", "topology_compact"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(name, getattr(self, name), "must be True or False")
        if not isinstance(self.weights, NLPWeights):
            raise InputError("weights", self.weights, "must be an NLPWeights")
        for name in ("lateral_samples", "overfly_samples", "adjust_rounds", "region_graph_sweeps"):
            value, least = getattr(self, name), 1 if name == "region_graph_sweeps" else 0
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise InputError(name, value, f"must be an integer of at least {least}")
        for name in ("rank_violation_weight", "rank_bound_weight", "rank_surprise_weight"):
            if getattr(self, name) is None and name == "rank_violation_weight":
                continue
            try:
                v.non_negative(getattr(self, name), name)
            except ScenarioError as exc:        # an option, not a scenario field
                raise InputError(exc.field, exc.value, exc.problem) from None
        for name in ("quality_slack", "learned_slack"):
            value = getattr(self, name)
            if value is None and name == "learned_slack":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not -0.5 < value < 1.0:
                raise InputError(name, value, "must be a number in (-0.5, 1)")
        share = self.adjust_below_share
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.0 <= share <= 1.0:
            raise InputError("adjust_below_share", share, "must be a number in [0, 1]")


@dataclass(eq=False)
class Candidate:
    """A chain a method met, with its verified metrics and its score J (lower is better)."""

    label: str
    relays: np.ndarray
    chain: np.ndarray
    metrics: Metrics
    score: float
    assignment: np.ndarray | None = None
    nlp: NLPSolution | None = None
    prior: np.ndarray | None = None     # the relays its movement is measured from (None: none)

    @property
    def feasible(self) -> bool:
        return self.metrics.feasible


def better(a: Candidate | None, b: Candidate | None) -> Candidate | None:
    """Hard constraints first, then the objective; ``a`` on a tie."""
    if a is None or b is None:
        return a or b
    if a.feasible != b.feasible:
        return a if a.feasible else b
    return a if a.score <= b.score else b


class SolveContext:
    """One call of ``solve()`` (see the module docstring). Methods read ``scenario``,
    ``options``, ``backend``, ``method_options``, ``rng`` and ``prior_relays`` and call the
    steps below; ``corridors``, ``problem`` and ``warm_relays()`` are computed on first use
    and timed, so a method that never needs them does not pay for them."""

    def __init__(self, scenario: Scenario, *, method: str, time_limit: float, options: RefineOptions,
                 backend: str | None = None, warm_start: WarmStart | None = None, prior=None,
                 rng: np.random.Generator | None = None, method_options: dict | None = None,
                 corridors: Corridors | None = None):
        self.scenario = scenario
        self.method = method
        self.options = options
        self.backend = backend
        self.method_options = dict(method_options or {})
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.time_limit = float(time_limit)
        self.start = time.perf_counter()
        self.deadline = self.start + self.time_limit
        self.timings: dict[str, float] = {}
        self.solver: dict = {"nlp_solves": 0, "nlp_iterations": 0}
        self.prior_relays = None
        if prior is not None:
            with within("prior"):
                self.prior_relays = as_chain(scenario, prior)[1:-1]
        self._warm_start = warm_start
        self._warm: Proposals | None = None
        self._corridors = corridors
        self._problem: CorridorProblem | None = None
        self._nlp = None
        self._ran_out: str | None = None
        self.best_seen: Candidate | None = None

    # -- the clock -------------------------------------------------------------------------

    def left(self) -> float:
        """Seconds left of the time limit (negative once it has passed)."""
        return self.deadline - time.perf_counter()

    def out_of_time(self, stage: str) -> bool:
        """True when the deadline has passed; the first stage that finds so is recorded and
        the Result then says ``timeout``."""
        if self.left() > 0:
            return False
        if self._ran_out is None:
            self._ran_out = stage
        return True

    @contextmanager
    def timed(self, stage: str) -> Iterator[None]:
        """Adds the block's wall time to ``timings_s[stage]``."""
        t = time.perf_counter()
        try:
            yield
        finally:
            self.timings[stage] = self.timings.get(stage, 0.0) + time.perf_counter() - t

    # -- cached inputs ---------------------------------------------------------------------

    @property
    def corridors(self) -> Corridors:
        if self._corridors is None:
            with self.timed("corridors"):
                self._corridors = free_space_corridors(self.scenario, method=self.options.corridor_method,
                                                       deadline=self.deadline)
        self.solver.setdefault("regions", self._corridors.n_regions)
        self.solver.setdefault("corridor_kind", self._corridors.kind)
        return self._corridors

    @property
    def problem(self) -> CorridorProblem:
        """The corridor model of the whole map (every allowed hop-region pair)."""
        if self._problem is None:
            corridors = self.corridors
            with self.timed("corridors"):
                self._problem = build_corridor_problem(self.scenario, corridors)
        return self._problem

    @property
    def has_warm_start(self) -> bool:
        """Whether the caller gave a warm start (else ``warm_relays`` takes the default)."""
        return self._warm_start is not None

    def warm_relays(self) -> np.ndarray:
        """The warm start's top-ranked chain (see :meth:`warm_proposals`)."""
        return self.warm_proposals().relays[0]

    def warm_proposals(self) -> Proposals:
        """The caller's warm start (default: the registered best start), proposed once. A
        default start that cannot serve this scenario (a learned model made for fewer relays,
        say) gives way to the coarse grid chain, and ``solver["warm_start_fallback"]`` says
        why; a start the caller gave is the caller's to fix, so its errors are raised. So does
        a default start not yet loaded in this process when less than ``COLD_LOAD_ALLOWANCE_S``
        is left: the first load (imports) cannot keep a deadline."""
        if self._warm is None:
            with self.timed("warm_start"):
                if self._warm_start is not None:
                    start = self._warm_start
                elif not default_warm_start_loaded() and self.left() < COLD_LOAD_ALLOWANCE_S:
                    # Its first load cannot be interrupted and would overrun the deadline.
                    start = CoarseChainStart()
                    self.solver["warm_start_fallback"] = (
                        f"the default start is not loaded in this process and {max(self.left(), 0):.2f} s are "
                        f"left (its first load takes seconds; ao.default_warm_start() loads it beforehand)")
                else:
                    start = default_warm_start()
                try:
                    self._warm = propose_all(start, self.scenario)
                except Exception as exc:
                    if self._warm_start is not None:
                        raise
                    self.solver["warm_start_fallback"] = f"{getattr(start, 'name', type(start).__name__)}: {exc}"
                    start = CoarseChainStart()
                    self._warm = propose_all(start, self.scenario)
            self.solver.setdefault("warm_start", getattr(start, "name", type(start).__name__))
        return self._warm

    def chain(self, relays: np.ndarray) -> np.ndarray:
        """(N+2, 3): the gateway, the relays, the target."""
        return np.vstack([self.scenario.gateway, relays, self.scenario.target])

    # -- the shared steps ------------------------------------------------------------------

    def score(self, metrics: Metrics, relays: np.ndarray, prior: np.ndarray | None) -> float:
        """J of the NLP's objective on the verified metrics (Mbit/s units)."""
        w = self.options.weights
        move = 0.0 if prior is None else float(np.sum((relays - prior) ** 2))
        return -metrics.c_bot_bps / 1e6 + w.delay * metrics.delay_s + w.move * move

    def verify(self, label: str, relays: np.ndarray, prior: np.ndarray | None = None,
               assignment: np.ndarray | None = None, nlp: NLPSolution | None = None) -> Candidate:
        """The exact verifier on ``relays`` (N, 3); Move is measured from ``prior`` when given.
        Every verified chain is remembered, so the best one met is never lost."""
        relays = np.asarray(relays, dtype=float)
        with self.timed("verify"):
            chain = self.chain(relays)
            m = evaluate(self.scenario, chain, None if prior is None else self.chain(prior))
        cand = Candidate(label, relays, chain, m, self.score(m, relays, prior), assignment, nlp,
                         None if prior is None else np.asarray(prior, dtype=float))
        self.best_seen = better(self.best_seen, cand)
        return cand

    def polish(self, label: str, start: np.ndarray, prior: np.ndarray | None = None,
               assignment: np.ndarray | None = None) -> Candidate:
        """The refinement NLP (IPOPT) from the relays ``start`` (N, 3), each hop held in its
        assigned free region; with no assignment, each hop gets the region that holds it or,
        where none does, the one it violates least. Movement is measured from ``prior``
        (default: the start itself). Returns the verified candidate."""
        start = np.asarray(start, dtype=float)
        prior = start if prior is None else prior
        problem = self.problem
        if assignment is None:
            assignment = nearest_assignment(problem, self.chain(start))
        if self._nlp is None:
            with self.timed("nlp_build"):
                self._nlp = refinement_nlp(self.scenario.relays, problem.A.shape[1])
        A, b = problem.region_halfspaces(assignment)
        self.out_of_time("the NLP polish")     # IPOPT is then refused at once; the Result says timeout
        with self.timed("nlp"):
            sol = self._nlp.solve(self.scenario, start, prior, A, b, self.options.weights, time_limit=self.left())
        self.solver["nlp_solves"] += 1
        self.solver["nlp_iterations"] += sol.iterations
        self.solver.setdefault("nlp_status", []).append(sol.return_status)
        relays = sol.relays if sol.relays is not None else start
        return self.verify(label, relays, prior, assignment, sol)

    def assignment_bound(self, assignment: np.ndarray) -> AssignmentBound:
        """The shortest longest hop any chain with ``assignment`` can have (a cone program,
        a few ms; see ``_assignment_bound``), and a chain that attains it."""
        with self.timed("assignment_bound"):
            return assignment_bound(self.problem, assignment)

    @property
    def reach_m(self) -> float:
        """The longest hop a feasible chain may have: range, and the minimum rate."""
        ch = self.scenario.channel
        rate = ch.range_for_rate_m(ch.min_rate_bps) if ch.min_rate_bps > 0 else np.inf
        return float(min(self.scenario.r_max, rate))

    def mi(self, problem: CorridorProblem, backend: str, time_limit: float | None = None,
           options: dict | None = None, compact: bool = False) -> CorridorSolution:
        """The corridor model ``problem`` with a mixed-integer backend, within the deadline."""
        limit = self.left() if time_limit is None else min(time_limit, self.left())
        with self.timed("mi"):
            sol = solve_corridor_problem(problem, backend, form=self.options.mi_form,
                                         time_limit=max(limit, 0.05), options=options, compact=compact)
        self.solver.setdefault("mi", []).append(sol.to_dict())
        return sol

    def result(self, best: Candidate | None, *, status_if_ok: Status = Status.FEASIBLE,
               fail_status: Status = Status.FAILED, message: str = "") -> Result:
        """The method's verified Result. When ``best`` is missing or fails the verifier, the
        best feasible chain met along the way (if any) is reported instead. When the deadline
        ended the method, the status is ``timeout`` (with the best chain met, if any)."""
        self.timings["total"] = time.perf_counter() - self.start
        if (best is None or not best.feasible) and self.best_seen is not None and self.best_seen.feasible:
            message = (message + "; " if message else "") + f"kept the best feasible chain met: {self.best_seen.label}"
            best = self.best_seen
        if self._ran_out is not None:
            self.solver["ran_out_in"] = self._ran_out
            note = f"the time limit of {self.time_limit:g} s ran out during {self._ran_out}"
            message = note + ("; " + message if message else "")
            status_if_ok = fail_status = Status.TIMEOUT
        method = self.method
        if best is None:
            return Result(method, fail_status, None, None, dict(self.timings), self.solver,
                          message or "no chain was found")
        if best.feasible:
            return Result(method, status_if_ok, best.chain, best.metrics, dict(self.timings), self.solver,
                          message or f"best candidate: {best.label}")
        why = "; ".join(best.metrics.violations(self.scenario)[:3])
        return Result(method, fail_status, best.chain, best.metrics, dict(self.timings), self.solver,
                      (message + "; " if message else "") + f"best chain fails the verifier: {why}")
