"""The solve context: what every method of ``solve()`` works with.

A method is a function ``method(ctx: SolveContext) -> Result``. The context holds the
scenario, its cached corridors and corridor problem, the caller's warm start and prior, a
seeded RNG, the deadline, per-stage timings and the record of what the solve did
(``record``, a ``SolveRecord``), and the three steps that
every method shares: ``polish`` (the refinement NLP from a chain), ``verify`` (the exact
verifier) and ``result`` (the verified ``Result``). Baselines and the paper's pipeline are
written against it alike, so they get the same budget, constraints and verifier.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterator

import numpy as np

from .._errors import within
from ..bounds._assignment import AssignmentBound, assignment_bound
from ..corridors._corridors import Corridors, free_space_corridors
from ..model._corridor_model import CorridorProblem, build_corridor_problem, nearest_assignment
from ..model.backends import CorridorSolution, solve_corridor_problem
from ..scene._metrics import Metrics, as_chain, evaluate
from ..scene._record import SolveRecord
from ..scene._result import Result, Status
from ..scene._scenario import Scenario
from ._free_hops import free_hop_refinement
from ._nlp import NLPSolution, _key, borrow_refinement_nlp
from ._objective import objective_value
from ._options import RefineOptions
from ._speed import SpeedLimit
from ._warmstart import (
    COLD_LOAD_ALLOWANCE_S,
    CoarseChainStart,
    Proposals,
    default_warm_start,
    default_warm_start_loaded,
    propose_all,
)

if TYPE_CHECKING:
    from ._warmstart import WarmStart

__all__ = ["Candidate", "SolveContext", "better"]

# The NLP builds this process has made (``_nlp._key``), and the time the last build for each
# relay count took: a build cannot stop part-way (3.6 s at 50 relays, 9 s on a loaded machine),
# so one for a new size is not begun with less time left than the last such build took.
_BUILT: set[tuple] = set()
_BUILD_S: dict[int, float] = {}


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
    speed_violation: str | None = None  # a tracking step's speed limit broken, in words (None: kept or none)

    @property
    def feasible(self) -> bool:
        return self.metrics.feasible and self.speed_violation is None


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
                 corridors: Corridors | None = None, speed_limit: SpeedLimit | None = None):
        self.scenario = scenario
        self.method = method
        self.options = options
        self.backend = backend
        self.method_options = dict(method_options or {})
        # A tracking step's limit on each relay's move: a hard constraint of every polish and a
        # check on every verified chain (None: a plain solve).
        self.speed_limit = speed_limit
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.time_limit = float(time_limit)
        self.start = time.perf_counter()
        self.deadline = self.start + self.time_limit
        self.timings: dict[str, float] = {}
        self.record = SolveRecord(nlp_solves=0, nlp_iterations=0)
        self.prior_relays = None
        if prior is not None:
            with within("prior"):
                self.prior_relays = as_chain(scenario, prior)[1:-1]
        self._warm_start = warm_start
        self._warm: Proposals | None = None
        self._corridors = corridors
        self._problem: CorridorProblem | None = None
        self._ran_out: str | None = None
        self.best_seen: Candidate | None = None

    # -- the clock -------------------------------------------------------------------------

    @property
    def solver(self) -> SolveRecord:
        """The record under its former name (a dict then); ``record`` is the one to use."""
        return self.record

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
        self.record.regions = self._corridors.n_regions
        self.record.corridor_kind = self._corridors.kind
        self.record.corridor_decomposition = self._corridors.decomposition
        coverage = self._corridors.coverage     # NaN: regions given without a scenario to measure against
        self.record.corridor_coverage = None if math.isnan(coverage) else coverage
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
        say) gives way to the coarse grid chain, and ``record.warm_start_fallback`` says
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
                    self.record.warm_start_fallback = (
                        f"the default start is not loaded in this process and {max(self.left(), 0):.2f} s are "
                        f"left (its first load takes seconds; ao.default_warm_start() loads it beforehand)")
                else:
                    start = default_warm_start()
                try:
                    self._warm = propose_all(start, self.scenario)
                except Exception as exc:
                    if self._warm_start is not None:
                        raise
                    self.record.warm_start_fallback = f"{getattr(start, 'name', type(start).__name__)}: {exc}"
                    start = CoarseChainStart()
                    self._warm = propose_all(start, self.scenario)
            if self.record.warm_start is None:
                self.record.warm_start = getattr(start, "name", type(start).__name__)
        return self._warm

    def chain(self, relays: np.ndarray) -> np.ndarray:
        """(N+2, 3): the gateway, the relays, the target."""
        return np.vstack([self.scenario.gateway, relays, self.scenario.target])

    # -- the shared steps ------------------------------------------------------------------

    def score(self, metrics: Metrics, relays: np.ndarray, prior: np.ndarray | None) -> float:
        """J of the NLP's objective on the verified metrics (see ``_objective``)."""
        return objective_value(metrics.c_bot_bps, metrics.delay_s, relays, prior, self.options.weights)

    def verify(self, label: str, relays: np.ndarray, prior: np.ndarray | None = None,
               assignment: np.ndarray | None = None, nlp: NLPSolution | None = None) -> Candidate:
        """The exact verifier on ``relays`` (N, 3); Move is measured from ``prior`` when given.
        Every verified chain is remembered, so the best one met is never lost."""
        relays = np.asarray(relays, dtype=float)
        with self.timed("verify"):
            chain = self.chain(relays)
            m = evaluate(self.scenario, chain, None if prior is None else self.chain(prior))
        cand = Candidate(label, relays, chain, m, self.score(m, relays, prior), assignment, nlp,
                         None if prior is None else np.asarray(prior, dtype=float),
                         None if self.speed_limit is None else self.speed_limit.violation(relays))
        self.best_seen = better(self.best_seen, cand)
        return cand

    def polish(self, label: str, start: np.ndarray, prior: np.ndarray | None = None,
               assignment: np.ndarray | None = None, duals: tuple[np.ndarray, np.ndarray] | None = None,
               near_optimum: bool = False) -> Candidate:
        """The refinement NLP (IPOPT) from the relays ``start`` (N, 3), each hop held in its
        assigned free region; with no assignment, each hop gets the region that holds it or,
        where none does, the one it violates least. Movement is measured from ``prior``
        (default: the start itself); ``duals``: (lam_x, lam_g) of an earlier polish of the same
        build, for a primal-dual warm start; ``near_optimum``: ``start`` is close to the
        polish's optimum (for example the assignment's cone-program chain), so IPOPT starts
        with a small barrier parameter. Under ``speed_limit`` every relay stays within its
        radius. Returns the verified candidate."""
        start = np.asarray(start, dtype=float)
        problem = self.problem
        if assignment is None:
            assignment = nearest_assignment(problem, self.chain(start))
        A, b = problem.region_halfspaces(assignment)
        return self.polish_in(label, start, A, b, prior, assignment, duals=duals, near_optimum=near_optimum)

    def polish_in(self, label: str, start: np.ndarray, A: np.ndarray, b: np.ndarray, prior: np.ndarray | None = None,
                  assignment: np.ndarray | None = None, pivots=None, relay_box=None, duals=None,
                  near_optimum: bool = False) -> Candidate:
        """The refinement NLP from ``start`` (N, 3) with each hop h held in ``A[h] x <= b[h]``
        ((N+1, F, 3), (N+1, F): any free convex regions) and, where given, ``pivots`` (the NLP's
        pivot and edge rows, (a, e, s[, c, d])), ``relay_box`` (lo, hi) (N, 3) bounds on the
        relays and ``duals`` (an earlier solve's ``NLPSolution.duals``, taken as
        ``RefinementNLP.adopted_duals`` says); ``assignment`` is only recorded. Under
        ``speed_limit`` every relay stays within its radius."""
        start = np.asarray(start, dtype=float)
        prior = start if prior is None else prior
        if self.out_of_time("the NLP polish"):
            # IPOPT would refuse at once; building its NLP first (seconds at 50 relays, once per
            # size) would overrun the deadline. The start is verified as it is.
            sol = NLPSolution(Status.FAILED, None, None, 0, 0.0, "TimeoutError: no time left for the NLP")
            self.record.count_nlp(sol.iterations, sol.return_status)
            return self.verify(label, start, prior, assignment, sol)
        n_pivots = 0 if pivots is None else pivots[1].shape[1]
        limit = self.speed_limit
        n = self.scenario.relays
        key = _key(n, A.shape[1], n_pivots, limit is not None)
        if key not in _BUILT and self.left() < _BUILD_S.get(n, 0.0):
            if self._ran_out is None:           # the Result says timeout: time cut the solve short
                self._ran_out = "the NLP polish (too little time left to build it)"
            sol = NLPSolution(Status.FAILED, None, None, 0, 0.0,
                              f"TimeoutError: {self.left():.2f} s left, less than a build of the NLP took "
                              f"({_BUILD_S[n]:.2f} s)")
            self.record.count_nlp(sol.iterations, sol.return_status)
            return self.verify(label, start, prior, assignment, sol)
        t_borrow = time.perf_counter()
        with self.timed("nlp"), borrow_refinement_nlp(n, A.shape[1], n_pivots, speed_limit=limit is not None) as nlp:
            duals = nlp.adopted_duals(duals)
            sol = nlp.solve(self.scenario, start, prior, A, b, self.options.weights, time_limit=self.left(),
                            pivots=pivots, relay_box=relay_box, duals=duals,
                            speed=None if limit is None else limit.nlp_data, near_optimum=near_optimum)
        if key not in _BUILT and sol.iterations:
            # the build: the borrow and the solve, less IPOPT's own time (its solvers are built on first use)
            ipopt_s = sol.stats.get("t_wall_solver_s", 0.0)
            _BUILT.add(key)
            _BUILD_S[n] = time.perf_counter() - t_borrow - (ipopt_s if np.isfinite(ipopt_s) else 0.0)
        self.record.count_nlp(sol.iterations, sol.return_status)
        relays = sol.relays if sol.relays is not None else start
        return self.verify(label, relays, prior, assignment, sol)

    def free_hops(self, best: Candidate | None) -> Candidate | None:
        """The free-hop refinement of ``best`` (``_free_hops``): hops leave their single
        corridor region while the bottleneck rises; ``best`` itself where nothing gains."""
        return free_hop_refinement(self, best)

    def assignment_bound(self, assignment: np.ndarray) -> AssignmentBound:
        """The shortest longest hop any chain with ``assignment`` can have (a cone program,
        a few ms; see ``bounds.assignment_bound``), and a chain that attains it."""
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
        self.record.mi = [*(self.record.mi or []), sol.to_dict()]
        return sol

    def no_region_result(self) -> Result | None:
        """INFEASIBLE when some hop has no free region within reach: no chain of the corridor
        model exists, whatever the method."""
        empty = self.problem.empty_hops()
        if not empty:
            return None
        return self.result(None, fail_status=Status.INFEASIBLE,
                           message=f"no free region is within reach of hop(s) {empty} "
                                   f"(clearance {self.scenario.clearance_m:g} m)")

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
            self.record.ran_out_in = self._ran_out
            note = f"the time limit of {self.time_limit:g} s ran out during {self._ran_out}"
            message = note + ("; " + message if message else "")
            status_if_ok = fail_status = Status.TIMEOUT
        method = self.method
        if best is None:
            return Result(method, fail_status, None, None, dict(self.timings), self.record,
                          message or "no chain was found")
        if best.feasible:
            return Result(method, status_if_ok, best.chain, best.metrics, dict(self.timings), self.record,
                          message or f"best candidate: {best.label}")
        why = "; ".join([*best.metrics.violations(self.scenario)[:3], *filter(None, [best.speed_violation])][:3])
        return Result(method, fail_status, best.chain, best.metrics, dict(self.timings), self.record,
                      (message + "; " if message else "") + f"best chain fails the verifier: {why}")
