"""The feasibility-first refinement pipeline and the public ``solve()``.

Methods (by name):

- ``arm2air``: the paper's refinement (Algorithm 1, lines 7-10). Candidates from the warm
  start, the prior, a blend of the two and laterally displaced samples; each candidate's
  hops are assigned the free regions that already hold them and polished by the NLP; hard
  constraints decide before the objective. When the best chain's quality is short (its
  longest hop exceeds the straight-line lower bound by more than ``quality_slack``), a
  topology search solves the corridor model restricted to regions near the chain, the
  prior and the coarse grid route (the chain's own regions, then one ring of neighbours),
  then endpoint adjustment re-assigns each hop to
  the region that now holds it with the most room and polishes again while that helps.
- ``micp``: the corridor model cold, with a named backend (default ``scip``, exact), then
  the same NLP polish on its assignment. Its solver statistics carry the certified optimum.
- ``nlp``: IPOPT once from the given chain alone, each hop held in the region that best
  fits it.

Every returned chain goes through the exact verifier; a chain that fails it is never
reported feasible.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ._coarse import coarse_chain
from ._corridor_model import CorridorProblem, build_corridor_problem, infer_assignment
from ._corridors import Corridors, free_space_corridors
from ._errors import InputError
from ._metrics import Metrics, as_chain, evaluate
from ._mi_backends import BACKENDS, CorridorSolution, solve_corridor_problem
from ._nlp import NLPSolution, NLPWeights, refinement_nlp
from ._result import Result, Status
from ._scenario import Scenario
from ._warmstart import default_warm_start, propose_relays

__all__ = ["METHODS", "RefineOptions", "solve"]

METHODS = ("arm2air", "micp", "nlp")
_MIN_GAIN = 0.005          # a topology step that shortens the longest hop by less ends the search


@dataclass(frozen=True)
class RefineOptions:
    """Settings of the pipeline. ``quality_slack`` was selected on the validation split; the
    others were set while developing and not tuned on a split."""

    margin_m: float = 0.25                 # building inflation of the free regions
    corridor_method: str = "auto"          # "boxes", "iris" or "auto"
    weights: NLPWeights = field(default_factory=NLPWeights)
    lateral_samples: int = 4               # geometrically diverse candidates
    # Topology search when D > (1 + slack) * D_lb; selected on the validation split by
    # `python -m studies.tune_refine` (the fastest slack keeping 95 % of maps within 1 %).
    quality_slack: float = 0.03
    # Topology search: (chain-index window, overlap-graph rings) of each restriction tried.
    topology_steps: tuple[tuple[int, int], ...] = ((1, 0), (1, 1))
    topology_backend: str = "highs"
    topology_backend_options: dict = field(default_factory=lambda: {"oa_rtol": 1e-2, "oa_rounds": 4})
    mi_form: str = "bigm"
    adjust_rounds: int = 3

    def __post_init__(self) -> None:
        if not (np.isfinite(self.margin_m) and self.margin_m >= 0):
            raise InputError("margin_m", self.margin_m, "must be a finite number >= 0")
        if self.topology_backend not in BACKENDS:
            raise InputError("topology_backend", self.topology_backend, f"must be one of {list(BACKENDS)}")
        if not isinstance(self.weights, NLPWeights):
            raise InputError("weights", self.weights, "must be an NLPWeights")


@dataclass(eq=False)
class _Candidate:
    label: str
    relays: np.ndarray
    chain: np.ndarray
    metrics: Metrics
    score: float
    assignment: np.ndarray | None
    nlp: NLPSolution | None

    @property
    def feasible(self) -> bool:
        return self.metrics.feasible


class _Run:
    """One solve: the scenario, its corridor model, the clock and the log."""

    def __init__(self, scenario: Scenario, options: RefineOptions, time_limit: float, corridors: Corridors | None):
        self.scn, self.options = scenario, options
        self.start = time.perf_counter()
        self.deadline = self.start + time_limit
        self.timings: dict[str, float] = {}
        self.solver: dict = {"nlp_solves": 0, "nlp_iterations": 0}
        t = time.perf_counter()
        self.corridors = corridors or free_space_corridors(scenario, method=options.corridor_method,
                                                           margin_m=options.margin_m)
        self.problem: CorridorProblem = build_corridor_problem(scenario, self.corridors)
        self._add("corridors", t)
        self.solver["regions"] = self.corridors.n_regions
        self.solver["corridor_kind"] = self.corridors.kind
        self.nlp = None

    def left(self) -> float:
        return self.deadline - time.perf_counter()

    def _add(self, stage: str, since: float) -> None:
        self.timings[stage] = self.timings.get(stage, 0.0) + time.perf_counter() - since

    def chain(self, relays) -> np.ndarray:
        return np.vstack([self.scn.gateway, relays, self.scn.target])

    def score(self, metrics: Metrics, relays: np.ndarray, prior: np.ndarray) -> float:
        """J of the NLP's objective on the verified metrics (Mbit/s units)."""
        w = self.options.weights
        return (-metrics.c_bot_bps / 1e6 + w.delay * metrics.delay_s
                + w.move * float(np.sum((relays - prior) ** 2)))

    def verify(self, label, relays, prior, assignment=None, nlp=None) -> _Candidate:
        t = time.perf_counter()
        chain = self.chain(relays)
        m = evaluate(self.scn, chain, self.chain(prior))
        self._add("verify", t)
        return _Candidate(label, relays, chain, m, self.score(m, relays, prior), assignment, nlp)

    def polish(self, label, start, prior, assignment) -> _Candidate:
        if self.nlp is None:
            t = time.perf_counter()
            self.nlp = refinement_nlp(self.scn.relays, self.problem.A.shape[1])
            self._add("nlp_build", t)
        A, b = self.problem.region_halfspaces(assignment)
        t = time.perf_counter()
        sol = self.nlp.solve(self.scn, start, prior, A, b, self.options.weights, time_limit=self.left())
        self._add("nlp", t)
        self.solver["nlp_solves"] += 1
        self.solver["nlp_iterations"] += sol.iterations
        self.solver.setdefault("nlp_status", []).append(sol.return_status)
        relays = sol.relays if sol.relays is not None else start
        return self.verify(label, relays, prior, assignment, sol)

    def mi(self, problem: CorridorProblem, backend: str, time_limit: float, options: dict | None = None) -> CorridorSolution:
        t = time.perf_counter()
        sol = solve_corridor_problem(problem, backend, form=self.options.mi_form,
                                     time_limit=max(min(time_limit, self.left()), 0.05), options=options)
        self._add("mi", t)
        self.solver.setdefault("mi", []).append(sol.to_dict())
        return sol

    def result(self, method: str, best: _Candidate | None, status_if_ok: Status, fail_status: Status,
               message: str) -> Result:
        self.timings["total"] = time.perf_counter() - self.start
        if best is None:
            return Result(method, fail_status, None, None, dict(self.timings), self.solver, message)
        if best.feasible:
            return Result(method, status_if_ok, best.chain, best.metrics, dict(self.timings), self.solver,
                          message or f"best candidate: {best.label}")
        why = "; ".join(best.metrics.violations(self.scn)[:3])
        return Result(method, fail_status, best.chain, best.metrics, dict(self.timings), self.solver,
                      (message + "; " if message else "") + f"best chain fails the verifier: {why}")


def _better(a: _Candidate | None, b: _Candidate | None) -> _Candidate | None:
    """Hard constraints first, then the objective."""
    if a is None or b is None:
        return a or b
    if a.feasible != b.feasible:
        return a if a.feasible else b
    return a if a.score <= b.score else b


def solve(scenario: Scenario, *, prior=None, warm_start=None, method: str = "arm2air", backend: str | None = None,
          time_limit: float = 30.0, options: RefineOptions | None = None, corridors: Corridors | None = None) -> Result:
    """Refine a relay chain for ``scenario`` and return a verified ``Result``.

    ``warm_start``: an object with ``propose(scenario) -> (N, 3)`` (default: the best start
    available, see ``default_warm_start``). ``prior``: the structural prior X0 of the
    movement term, (N, 3) relays or (N+2, 3) chain (default: the warm start). ``backend``:
    the mixed-integer backend of ``micp`` (default ``scip``) and of the topology search.
    ``time_limit`` in seconds bounds the whole call.
    """
    if not isinstance(scenario, Scenario):
        raise InputError("scenario", type(scenario).__name__, "must be a Scenario")
    if method not in METHODS:
        raise InputError("method", method, f"must be one of {list(METHODS)}")
    if backend is not None and backend not in BACKENDS:
        raise InputError("backend", backend, f"must be one of {list(BACKENDS)}")
    if not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise InputError("time_limit", time_limit, "must be a positive number of seconds")
    options = options or RefineOptions()
    if backend is not None and method == "arm2air":
        options = replace(options, topology_backend=backend)

    t0 = time.perf_counter()
    span = float(np.linalg.norm(scenario.target - scenario.gateway))
    reach = scenario.n_hops * scenario.r_max
    if span > reach * (1 + 1e-12):
        return Result(method, Status.INFEASIBLE, None, None, {"total": time.perf_counter() - t0}, {},
                      f"the target is {span:.3f} m from the gateway, beyond {scenario.n_hops} hops of "
                      f"r_max = {scenario.r_max:g} m ({reach:.3f} m)")

    run = _Run(scenario, options, time_limit, corridors)
    empty = run.problem.empty_hops()
    if empty:
        return run.result(method, None, Status.FEASIBLE, Status.INFEASIBLE,
                          f"no free region is within reach of hop(s) {empty} (margin {options.margin_m:g} m)")
    t = time.perf_counter()
    start = None
    if method != "micp" or warm_start is not None:
        start = propose_relays(warm_start if warm_start is not None else default_warm_start(), scenario)
    run._add("warm_start", t)
    prior_relays = as_chain(scenario, prior)[1:-1] if prior is not None else start
    if method == "arm2air":
        return _arm2air(run, start, prior_relays)
    if method == "micp":
        return _micp(run, backend or "scip", prior_relays)
    return _nlp_only(run, start, prior_relays)


# --------------------------------------------------------------------------------------


def _candidates(scn: Scenario, warm: np.ndarray, prior: np.ndarray, n_lateral: int):
    """Warm start, prior, their blend, and chains displaced sideways (sin profile, so the
    ends stay put) by growing fractions of the gateway-target span, alternating sides."""
    yield "warm start", warm
    if not np.allclose(prior, warm):
        yield "prior", prior
        yield "blend 0.5", 0.5 * (warm + prior)
    axis = scn.target - scn.gateway
    side = np.array([-axis[1], axis[0], 0.0])
    norm = np.linalg.norm(side)
    if norm == 0 or n_lateral == 0:
        return
    side /= norm
    s = np.arange(1, scn.relays + 1) / (scn.relays + 1)
    profile = np.sin(np.pi * s)[:, None] * side[None]
    span = np.linalg.norm(axis)
    for k in range(n_lateral):
        amount = (0.12 + 0.12 * (k // 2)) * span * (1 if k % 2 == 0 else -1)
        yield f"lateral {amount:+.1f} m", warm + amount * profile


def _quality_ok(run: _Run, cand: _Candidate | None) -> bool:
    if cand is None or not cand.feasible:
        return False
    d_lb = np.linalg.norm(run.scn.target - run.scn.gateway) / run.scn.n_hops
    return cand.metrics.d_max_m <= (1 + run.options.quality_slack) * d_lb


def _arm2air(run: _Run, warm: np.ndarray, prior: np.ndarray) -> Result:
    opts = run.options
    best = None
    tried = 0
    for label, relays in _candidates(run.scn, warm, prior, opts.lateral_samples):
        if run.left() <= 0:
            break
        assignment = infer_assignment(run.problem, run.chain(relays))
        if assignment is None:
            continue
        tried += 1
        best = _better(best, run.polish(label, relays, prior, assignment))
        if _quality_ok(run, best):
            break
    run.solver["candidates_polished"] = tried
    if not _quality_ok(run, best):
        run.solver["topology_search"] = True
        bases = [run.chain(prior)] + ([best.chain] if best is not None and best.feasible else [run.chain(warm)])
        # A route of its own, from the free-space grid, so that a warm start on the wrong
        # side of a block does not confine the search to that side.
        t = time.perf_counter()
        coarse = coarse_chain(run.scn)
        run._add("coarse_route", t)
        if coarse.chain is not None:
            bases.append(coarse.chain)
        for window, rings in opts.topology_steps:
            if run.left() <= 0:
                break
            allowed = np.zeros_like(run.problem.allowed)
            for base in bases:
                allowed |= run.problem.restrict_near(run.corridors, base, window, rings).allowed
            sub = run.problem.with_allowed(allowed, f"near prior/best: window {window}, {rings} ring(s)")
            sol = run.mi(sub, opts.topology_backend, run.left(), options=opts.topology_backend_options)
            if sol.relays is None:
                continue
            label = f"topology search (window {window}, {rings} ring)"
            found = run.polish(label, sol.relays, prior, sol.assignment)
            gained = best is None or not best.feasible or (
                found.feasible and found.metrics.d_max_m < (1 - _MIN_GAIN) * best.metrics.d_max_m)
            best = _better(best, found)
            if _quality_ok(run, best) or not gained:
                break           # good enough, or the neighbourhood holds nothing better
    best = _adjust(run, best, prior)
    return run.result("arm2air", best, Status.FEASIBLE, Status.FAILED, "")


def _adjust(run: _Run, best: _Candidate | None, prior: np.ndarray) -> _Candidate | None:
    """Endpoint adjustment: re-assign each hop to the region that holds it with the most
    room and polish again, while the assignment changes and the chain improves."""
    if best is None or not best.feasible:
        return best
    for _ in range(run.options.adjust_rounds):
        if run.left() <= 0:
            break
        assignment = infer_assignment(run.problem, best.chain)
        if assignment is None or (best.assignment is not None and np.array_equal(assignment, best.assignment)):
            break
        cand = run.polish(best.label + " + adjusted", best.relays, prior, assignment)
        if _better(best, cand) is best:
            break
        best = cand
    return best


def _micp(run: _Run, backend: str, prior: np.ndarray | None) -> Result:
    sol = run.mi(run.problem, backend, run.left())
    run.solver["backend"] = backend
    run.solver["certified"] = sol.status is Status.OPTIMAL and backend != "gcs"
    if sol.objective is not None:
        run.solver["mi_longest_hop_m"] = sol.objective
        run.solver["mi_bottleneck_bps"] = float(run.scn.channel.capacity_bps(sol.objective))
    if sol.bound is not None:
        run.solver["mi_bound_m"] = sol.bound
    if sol.relays is None:
        return run.result("micp", None, Status.FEASIBLE, sol.status,
                          f"{backend}: {sol.message}")
    prior = sol.relays if prior is None else prior
    raw = run.verify(f"{backend} solution", sol.relays, prior, sol.assignment)
    best = _better(raw, run.polish(f"{backend} + polish", sol.relays, prior, sol.assignment))
    ok = Status.OPTIMAL if sol.status is Status.OPTIMAL else Status.FEASIBLE
    fail = sol.status if sol.status is not Status.OPTIMAL else Status.FAILED
    return run.result("micp", best, ok, fail, f"{backend}: {sol.message}; kept {best.label}")


def _nlp_only(run: _Run, start: np.ndarray, prior: np.ndarray) -> Result:
    chain = run.chain(start)
    assignment = infer_assignment(run.problem, chain)
    if assignment is None:
        # Each hop in the allowed region it violates least; IPOPT must then find the way.
        slack = np.min(run.problem.b[None] - np.einsum("rfd,kd->krf", run.problem.A, chain), axis=2)
        hop = np.where(run.problem.allowed, np.minimum(slack[:-1], slack[1:]), -np.inf)
        assignment = np.argmax(hop, axis=1)
    cand = run.polish("IPOPT from the given chain", start, prior, assignment)
    fail = Status.INFEASIBLE if cand.nlp is not None and cand.nlp.status is Status.INFEASIBLE else Status.FAILED
    return run.result("nlp", cand, Status.FEASIBLE, fail, f"IPOPT: {cand.nlp.return_status if cand.nlp else 'n/a'}")
