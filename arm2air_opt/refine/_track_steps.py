"""The steps of a track: one solve per step under the speed limit, and the ``arm2air`` step's
light path.

Every method is tracked by re-solving each step from the previous chain (``resolve_tracker``):
its context carries the speed limit, so every polish keeps it, and every chain it returns is
checked against it (``keep_speed`` cuts a chain that breaks it back to the limit and calls the
step infeasible). ``arm2air`` has a lighter step (``arm2air_tracker``): the previous chain
polished under the speed limit with the regions its hops used, re-assigned as the hops move;
the full pipeline (its candidates from the previous chain) runs only when that finds no
feasible chain.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from .._errors import DeadlineExceeded
from ..corridors._corridors import Corridors
from ..model._corridor_model import infer_assignment, nearest_assignment
from ..scene._metrics import evaluate, straight_chain
from ..scene._result import Result, Status
from ..scene._scenario import Scenario
from ._context import SolveContext, better
from ._methods import get_method
from ._options import RefineOptions
from ._pipeline import arm2air
from ._solve import solve, static_infeasibility
from ._speed import SpeedLimit
from ._warmstart import ChainStart, WarmStart

__all__ = ["TrackInputs", "arm2air_tracker", "keep_speed", "resolve_tracker"]

_LIGHT_ROUNDS = 2        # re-assignments after the first polish of the light path, each one polish
_GOAL_EVERY = 4          # steps between two plain solves of the goal the light path migrates toward,
_GOAL_EVERY_MAX = 8      # doubled up to this after a goal not worth migrating to (the light path keeps up)
_GOAL_AGE_FAILING = 2    # steps between two goal solves while the light path fails
_GOAL_GAIN = 0.03        # a goal this much above the light path's bottleneck is worth migrating to
_MIGRATE_DIP = 0.1       # a migration step may lose this share of the light path's bottleneck
_AT_RISK = 0.5           # ... and any share once the light path is below this share of the goal's
_GOAL_SHARE = 0.5        # of a step's time limit, at most, for the goal's plain solve,
_GOAL_RESERVE = 0.3      # and it leaves this share of the limit to the step (a solve overruns its limit a little)
_GOAL_LEAST_S = 0.02     # a goal solve with less time than this is not started
_FREE_HOP_ROUNDS = 2     # a step's free-hop rounds at most (solve's 8 would cost more than the step has)


@dataclass(frozen=True, eq=False)
class TrackInputs:
    """What a tracker gets: one validated scenario per step (its gateway and target), the
    step ``dt`` (s) and ``v_max`` (m/s), the time limits of the first step (the deployment)
    and of each later one (s), the rng, the regions built once for every step (None: each
    step builds its own), and solve's ``options``, ``method``, ``method_options`` and
    ``warm_start`` (the deployment's start)."""

    scenarios: tuple[Scenario, ...]
    dt: float
    v_max: float
    first_time_limit: float
    time_limit: float
    rng: np.random.Generator
    corridors: Corridors | None
    options: RefineOptions
    method: str
    method_options: dict
    warm_start: WarmStart | None = None

    @property
    def radius_m(self) -> float:
        """How far a relay may move in one step: v_max dt."""
        return self.v_max * self.dt


def deploy(inputs: TrackInputs) -> tuple[Result, float]:
    """Step 0: a plain solve of the first scenario from the default (or given) start."""
    t0 = time.perf_counter()
    res = solve(inputs.scenarios[0], method=inputs.method, warm_start=inputs.warm_start,
                time_limit=inputs.first_time_limit, options=inputs.options, corridors=inputs.corridors,
                rng=inputs.rng, method_options=inputs.method_options or None)
    elapsed = time.perf_counter() - t0
    res.solver.track_step, res.solver.track_path = 0, "deploy"
    return res, elapsed


def held_relays(scn: Scenario, res: Result, previous: np.ndarray | None) -> np.ndarray:
    """Where the relays are after a step: the step's chain, or where they were when it gave
    none (the straight line when the deployment gave none)."""
    if res.chain is not None:
        return res.chain[1:-1]
    return straight_chain(scn)[1:-1] if previous is None else previous


def keep_speed(scn: Scenario, res: Result, limit: SpeedLimit) -> Result:
    """``res`` when its chain keeps the speed limit; else the chain with every relay's move cut
    to the limit, verified, and reported infeasible with the reason (or feasible, should the
    cut chain pass the verifier). A step without a chain holds the relays where they were."""
    rec = res.solver
    rec.speed_limit_m = limit.radius_m
    relays = limit.anchors if res.chain is None else res.chain[1:-1]
    why = limit.violation(relays)
    if why is None:
        rec.max_move_m = float(np.max(limit.moves_m(relays)))
        return res
    clipped = limit.clip(relays)
    rec.speed_clipped = True
    rec.max_move_m = float(np.max(limit.moves_m(clipped)))
    chain = np.vstack([scn.gateway, clipped, scn.target])
    m = evaluate(scn, chain, np.vstack([scn.gateway, limit.anchors, scn.target]))
    status = Status.FEASIBLE if m.feasible else Status.INFEASIBLE
    tail = "" if m.feasible else "; " + "; ".join(m.violations(scn)[:2])
    return Result(res.method, status, chain, m, dict(res.timings_s), rec,
                  f"no chain within the speed limit: {why}; moves cut to the limit{tail} ({res.message})")


def _context(inputs: TrackInputs, k: int, relays: np.ndarray, method: str) -> SolveContext:
    scn = inputs.scenarios[k]
    chain = np.vstack([scn.gateway, relays, scn.target])
    options = inputs.options
    if method == "arm2air":
        options = replace(options, free_hop_rounds=min(options.free_hop_rounds, _FREE_HOP_ROUNDS))
    ctx = SolveContext(scn, method=method, time_limit=inputs.time_limit, options=options,
                       warm_start=ChainStart(chain, name="previous chain"), prior=chain, rng=inputs.rng,
                       method_options=inputs.method_options, corridors=inputs.corridors,
                       speed_limit=SpeedLimit(relays, inputs.radius_m))
    ctx.record.track_step = k
    return ctx


def _run(ctx: SolveContext, fn) -> Result:
    """A method on a prepared context, as ``solve`` runs it."""
    if (why := static_infeasibility(ctx.scenario)) is not None:
        return ctx.result(None, fail_status=Status.INFEASIBLE, message=why)
    try:
        return fn(ctx)
    except DeadlineExceeded as exc:
        ctx.out_of_time(exc.stage)
        return ctx.result(None, fail_status=Status.TIMEOUT)


def resolve_tracker(inputs: TrackInputs) -> Iterator[tuple[Result, float]]:
    """Any registered method: step 0 deploys; each later step solves afresh from the previous
    chain (warm start and prior) with the speed limit on its context."""
    fn = get_method(inputs.method).fn
    res, elapsed = deploy(inputs)
    relays = held_relays(inputs.scenarios[0], res, None)
    yield res, elapsed
    for k in range(1, len(inputs.scenarios)):
        t0 = time.perf_counter()
        ctx = _context(inputs, k, relays, inputs.method)
        res = _run(ctx, fn)
        res.solver.track_path = "resolve"
        res = keep_speed(ctx.scenario, res, ctx.speed_limit)
        elapsed = time.perf_counter() - t0
        relays = held_relays(ctx.scenario, res, relays)
        yield res, elapsed


def light_step(ctx: SolveContext, duals: tuple | None = None):
    """The previous chain re-planned for the new target under the speed limit. Where it is
    still feasible, free-hop rounds straight from it (a solve's chain has left its corridor
    regions, and a corridor polish would drag it back); else it is polished in the regions its
    hops lie in (the least violated where a hop left them), re-assigned to the regions that
    hold the new hops with the most room while that changes and gains, and then given the
    free-hop rounds."""
    prev = ctx.speed_limit.anchors
    here = ctx.verify("previous chain", prev, prev)
    if here.feasible:
        return ctx.free_hops(here)
    problem = ctx.problem
    assignment = nearest_assignment(problem, ctx.chain(prev))
    best = ctx.polish("previous chain", prev, prev, assignment, duals=duals)
    for _ in range(_LIGHT_ROUNDS):
        again = infer_assignment(problem, best.chain)
        if again is None or np.array_equal(again, best.assignment) or ctx.out_of_time("re-assignment"):
            break
        cand = ctx.polish("previous chain + re-assigned", best.relays, prev, again)
        if better(best, cand) is best:
            break
        best = cand
    return ctx.free_hops(best)


class _Goal:
    """The chain the light path migrates toward: a plain solve of a recent step (no speed limit),
    refreshed every ``every`` steps: ``_GOAL_EVERY``, doubled (up to ``_GOAL_EVERY_MAX``) after
    each refresh that finds no goal worth migrating to, and every ``_GOAL_AGE_FAILING`` steps
    while the light path fails."""

    def __init__(self) -> None:
        self.relays: np.ndarray | None = None
        self.c_bot_bps = 0.0
        self.age = 0
        self.every = _GOAL_EVERY

    def due(self, light) -> bool:
        # where the light path fails, a goal of the step before serves (the target moved a step):
        # a solve every step there would take the time the step needs to reach it
        return self.relays is None or self.age >= (_GOAL_AGE_FAILING if not light.feasible else self.every)

    def worth(self, c_light: float) -> bool:
        """Whether the goal's bottleneck is ``_GOAL_GAIN`` above ``c_light`` (bit/s)."""
        return self.relays is not None and self.c_bot_bps > (1 + _GOAL_GAIN) * c_light

    def refresh(self, ctx: SolveContext, inputs: TrackInputs, c_light: float) -> None:
        limit = min(_GOAL_SHARE * inputs.time_limit, ctx.left() - _GOAL_RESERVE * inputs.time_limit)
        if limit < _GOAL_LEAST_S:
            return                  # still due: the next step refreshes it
        with ctx.timed("goal"):
            res = solve(ctx.scenario, time_limit=limit, options=ctx.options, corridors=inputs.corridors,
                        rng=inputs.rng)
        self.age = 0
        if res.feasible:
            self.set(res.chain[1:-1], float(res.metrics.c_bot_bps))
        self.every = _GOAL_EVERY if self.worth(c_light) else min(2 * self.every, _GOAL_EVERY_MAX)

    def set(self, relays: np.ndarray, c_bot_bps: float) -> None:
        self.relays, self.c_bot_bps = relays, c_bot_bps


def _toward_goal(ctx: SolveContext, goal: _Goal):
    """The previous chain moved toward the goal as far as the speed limit lets each relay, then
    polished under the limit (the goal itself, polished, once it is within reach)."""
    prev = ctx.speed_limit.anchors
    start = ctx.speed_limit.clip(goal.relays)
    cand = ctx.polish("toward the goal", start, prev)
    return better(cand, ctx.verify("toward the goal (unpolished)", start, prev))


def arm2air_step(ctx: SolveContext, inputs: TrackInputs, goal: _Goal) -> Result:
    """One ``arm2air`` tracking step: the light path; where the goal (refreshed when due) is
    worth it (its bottleneck ``_GOAL_GAIN`` above the light path's), the goal approached within
    the speed limit, taken while the migration stays affordable, else the better of the two; the full
    pipeline from the previous chain when neither is feasible."""
    light = light_step(ctx)
    best, path = light, "light"
    c_light = light.metrics.c_bot_bps if light.feasible else 0.0
    goal.age += 1
    if goal.due(light) and not ctx.out_of_time("goal"):
        goal.refresh(ctx, inputs, c_light)
    # Toward a goal only where it is worth it: within _GOAL_GAIN the light path's free-hop
    # rounds already follow the same chain, and a polish per step would double the step's cost.
    if goal.worth(c_light) and not ctx.out_of_time("toward the goal"):
        moved = _toward_goal(ctx, goal)
        # A migration may cost a little on the way (a topology switch dips), never much while
        # the old chain still serves; once that chain has fallen far below the goal it goes on.
        affordable = moved.metrics.c_bot_bps >= (1 - _MIGRATE_DIP) * c_light or c_light < _AT_RISK * goal.c_bot_bps
        if moved.feasible and (affordable or better(light, moved) is moved):
            best, path = moved, "goal"
    if not best.feasible and not ctx.out_of_time("the pipeline"):
        ctx.record.track_path = "fallback"
        return _run(ctx, arm2air)
    ctx.record.track_path = path
    ctx.record.winner = best.label
    return ctx.result(best, message=f"{path}: {best.label}")


def arm2air_tracker(inputs: TrackInputs) -> Iterator[tuple[Result, float]]:
    """``arm2air``: step 0 deploys; each later step is ``arm2air_step``."""
    res, elapsed = deploy(inputs)
    relays = held_relays(inputs.scenarios[0], res, None)
    goal = _Goal()
    if res.feasible:
        goal.set(relays, float(res.metrics.c_bot_bps))
    yield res, elapsed
    for k in range(1, len(inputs.scenarios)):
        t0 = time.perf_counter()
        ctx = _context(inputs, k, relays, "arm2air")
        if (why := static_infeasibility(ctx.scenario)) is not None:
            res = ctx.result(None, fail_status=Status.INFEASIBLE, message=why)
        else:
            try:
                res = arm2air_step(ctx, inputs, goal)
            except DeadlineExceeded as exc:
                ctx.out_of_time(exc.stage)
                res = ctx.result(None, fail_status=Status.TIMEOUT)
        res = keep_speed(ctx.scenario, res, ctx.speed_limit)
        elapsed = time.perf_counter() - t0
        relays = held_relays(ctx.scenario, res, relays)
        yield res, elapsed


def step_scenarios(scn: Scenario, targets: np.ndarray, gateways: np.ndarray) -> list[Scenario]:
    """One scenario per step: ``scn`` with that step's gateway and target (validated)."""
    return [replace(scn, gateway=g, target=t) for g, t in zip(gateways, targets)]
