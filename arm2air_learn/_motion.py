"""Collision checking of arm capsules against scene boxes, and joint-space planning (OMPL).

An arm is a chain of capsules around its skeleton segments (radius ``ArmSpec.link_radius``).
A configuration collides when a moving capsule touches a box (segment-to-box distance <=
radius), dips below the floor, or touches a non-adjacent capsule of the same arm.
Self-collision pairs are the segment pairs whose chain gap (the summed length of the
segments between them) is at least the sum of their radii: closer pairs meet at a joint in
every configuration and are left out, as URDF/SRDF files do with "adjacent" links.

Planning: RRT-Connect (default) in joint space under a deterministic budget of collision
checks and a wall-clock limit, OMPL's path simplification, interpolation to a fixed number
of waypoints, and an independent recheck of every waypoint and every straight segment
between them at a finer resolution. Every outcome is a :class:`MotionResult` with a status;
nothing is raised for a planning failure.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from arm2air_opt import InputError

from ._arm_scenes import ArmScene
from ._arms import ArmSpec, load_arm
from ._kinematics import check_configurations, dh_joint_positions

__all__ = [
    "point_box_distance", "segment_box_distance", "segment_segment_distance", "ArmCollisionChecker",
    "MotionResult", "PLANNERS", "MOTION_STATUSES", "plan_motion", "sample_configuration", "plan_scene_motion",
    "interpolate_waypoints",
]

PLANNERS = ("rrtconnect", "rrt")
MOTION_STATUSES = ("ok", "no_start", "no_goal", "invalid_start", "invalid_goal", "no_path", "timeout",
                   "recheck_failed")


# ---------------------------------------------------------------------------- distances


def point_box_distance(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(...,) Euclidean distance [m] from points p (..., 3) to boxes [lo, hi] (..., 3); 0 inside."""
    return np.linalg.norm(p - np.clip(p, lo, hi), axis=-1)


def segment_box_distance(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(...,) exact distance [m] from segments a-b (..., 3) to boxes [lo, hi] (..., 3) (broadcast).

    The squared distance along the segment, f(t), is convex and piecewise quadratic with
    breaks where the segment crosses a slab plane; its minimum is at a break or at the
    stationary point of one piece, so these 8 + 7 candidates are evaluated exactly.
    """
    a, b, lo, hi = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (a, b, lo, hi)))
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.concatenate([(lo - a) / d, (hi - a) / d], axis=-1)
    cross = np.where(np.isfinite(cross), cross, 0.0)
    ends = np.broadcast_to(np.array([0.0, 1.0]), a.shape[:-1] + (2,))
    t = np.sort(np.clip(np.concatenate([ends, cross], axis=-1), 0.0, 1.0), axis=-1)  # (..., 8)
    t0, t1 = t[..., :-1], t[..., 1:]
    mid = 0.5 * (t0 + t1)  # (..., 7): on each piece the set of axes outside the box is fixed
    p = a[..., None, :] + mid[..., None] * d[..., None, :]
    near = np.clip(p, lo[..., None, :], hi[..., None, :])
    out = (p < lo[..., None, :]) | (p > hi[..., None, :])
    dd = d[..., None, :]
    num = np.sum(np.where(out, dd * (near - a[..., None, :]), 0.0), axis=-1)
    den = np.sum(np.where(out, dd * dd, 0.0), axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        stat = np.where(den > 0.0, num / den, mid)
    stat = np.clip(stat, t0, t1)
    cand = np.concatenate([t, stat], axis=-1)  # (..., 15)
    q = a[..., None, :] + cand[..., None] * d[..., None, :]
    return np.min(point_box_distance(q, lo[..., None, :], hi[..., None, :]), axis=-1)


def segment_segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """(...,) exact distance [m] between segments p1-q1 and p2-q2 (..., 3) (broadcast).

    The closest-point parameters of Ericson, Real-Time Collision Detection, 5.1.9, with the
    degenerate (zero-length, parallel) cases handled by the same clamps.
    """
    p1, q1, p2, q2 = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (p1, q1, p2, q2)))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    b, c, f = np.sum(d1 * d2, -1), np.sum(d1 * r, -1), np.sum(d2 * r, -1)
    eps = 1e-18
    a_ok, e_ok = a > eps, e > eps
    safe_a, safe_e = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > eps * np.maximum(a * e, eps), (b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    t = (b * s + f) / safe_e
    s = np.where(t < 0.0, np.clip(-c / safe_a, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / safe_a, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments: a point against a segment, or two points
    s = np.where(e_ok, s, np.clip(-c / safe_a, 0.0, 1.0))
    t = np.where(e_ok, t, 0.0)
    s = np.where(a_ok, s, 0.0)
    t = np.where(a_ok, t, np.where(e_ok, np.clip(f / safe_e, 0.0, 1.0), 0.0))
    c1 = p1 + s[..., None] * d1
    c2 = p2 + t[..., None] * d2
    return np.linalg.norm(c1 - c2, axis=-1)


# ---------------------------------------------------------------------------- collisions


class ArmCollisionChecker:
    """Collision test of an arm among the boxes of a scene; build once, call many times.

    ``in_collision(q)`` takes (B, n) configurations [rad] and returns (B,) bools; a
    configuration outside the joint limits counts as colliding.
    """

    def __init__(self, arm: ArmSpec | str, scene: ArmScene | None = None, *, self_collision: bool = True,
                 limit_tol: float = 1e-12):
        self.arm = load_arm(arm)
        if scene is not None and not isinstance(scene, ArmScene):
            raise InputError("scene", scene, "must be an ArmScene")
        self.scene = scene
        self.lo = scene.lo if scene is not None else np.zeros((0, 3))
        self.hi = scene.hi if scene is not None else np.zeros((0, 3))
        self.floor_z = scene.floor_z if scene is not None else -np.inf
        self.limit_tol = float(limit_tol)
        arm = self.arm
        # segments that never move (the base column) stand clear of every scene by design
        probes = np.stack([arm.lower, arm.upper, arm.home(), 0.3 * arm.lower + 0.7 * arm.upper])
        pts = dh_joint_positions(arm, probes)
        fixed = np.all(np.abs(pts - pts[:1]) < 1e-12, axis=(0, 2))  # (K,)
        k = arm.n_nodes - 1
        self.moving = np.array([s for s in range(k) if not (fixed[s] and fixed[s + 1])])
        self.radius = arm.link_radius[self.moving]
        home = dh_joint_positions(arm, arm.home())
        seg_len = np.linalg.norm(np.diff(home, axis=0), axis=1)  # lengths do not depend on q
        pairs = []
        if self_collision:
            for i in range(k):
                for j in range(i + 2, k):
                    if seg_len[i + 1:j].sum() >= arm.link_radius[i] + arm.link_radius[j]:
                        pairs.append((i, j))
        self.self_pairs = np.array(pairs, dtype=int).reshape(-1, 2)

    def clearance(self, q: object) -> np.ndarray:
        """(B,) least signed gap [m] over all checked pairs: distance minus radii (< 0: overlap)."""
        q = np.atleast_2d(check_configurations(self.arm, q))
        p = dh_joint_positions(self.arm, q)
        return self._gaps(p, exact=True)

    def in_collision(self, q: object) -> np.ndarray:
        """(B,) True where a configuration collides or leaves the joint limits."""
        q = np.atleast_2d(check_configurations(self.arm, q))
        bad = np.any((q < self.arm.lower - self.limit_tol) | (q > self.arm.upper + self.limit_tol), axis=1)
        p = dh_joint_positions(self.arm, q)
        return bad | (self._gaps(p, exact=False) <= 0.0)

    def _gaps(self, p: np.ndarray, exact: bool) -> np.ndarray:
        """(B,) least gap; when not ``exact``, pairs whose bounding boxes are apart count +inf."""
        n = p.shape[0]
        gap = np.full(n, np.inf)
        a, b = p[:, self.moving], p[:, self.moving + 1]  # (B, S, 3)
        r = self.radius
        if np.isfinite(self.floor_z):
            gap = np.minimum(gap, np.min(np.minimum(a[..., 2], b[..., 2]) - self.floor_z - r, axis=1))
        if len(self.lo):
            seg_lo = np.minimum(a, b) - r[:, None]
            seg_hi = np.maximum(a, b) + r[:, None]
            if exact:
                idx = np.nonzero(np.ones((n, len(r), len(self.lo)), bool))
            else:  # bounding boxes apart: no contact, skip the exact distance
                idx = np.nonzero(np.all((seg_lo[:, :, None] <= self.hi) & (seg_hi[:, :, None] >= self.lo), axis=-1))
            if idx[0].size:
                dist = segment_box_distance(a[idx[0], idx[1]], b[idx[0], idx[1]], self.lo[idx[2]], self.hi[idx[2]])
                per = np.full(n, np.inf)
                np.minimum.at(per, idx[0], dist - r[idx[1]])
                gap = np.minimum(gap, per)
        if len(self.self_pairs):
            i, j = self.self_pairs[:, 0], self.self_pairs[:, 1]
            dist = segment_segment_distance(p[:, i], p[:, i + 1], p[:, j], p[:, j + 1])
            rad = self.arm.link_radius[i] + self.arm.link_radius[j]
            gap = np.minimum(gap, np.min(dist - rad, axis=1))
        return gap

    def segment_in_collision(self, q0: np.ndarray, q1: np.ndarray, resolution: float) -> bool:
        """Whether the straight joint-space segment q0 -> q1 collides, checked at configurations
        no more than ``resolution`` [rad] apart in every joint (both ends included)."""
        steps = max(1, int(math.ceil(float(np.max(np.abs(q1 - q0))) / resolution)))
        s = np.linspace(0.0, 1.0, steps + 1)[:, None]
        return bool(np.any(self.in_collision(q0 + s * (q1 - q0))))


# ---------------------------------------------------------------------------- sampling


def sample_configuration(checker: ArmCollisionChecker, region_lo: np.ndarray, region_hi: np.ndarray,
                         rng: np.random.Generator, *, batch: int = 2048, max_batches: int = 40) -> np.ndarray | None:
    """(n,) a uniformly drawn collision-free configuration whose flange lies in the box
    [region_lo, region_hi] [m], or None when ``max_batches`` batches found none."""
    arm = checker.arm
    lower, upper = arm.planning_limits()
    for _ in range(max_batches):
        q = rng.uniform(lower, upper, size=(batch, arm.dof))
        flange = dh_joint_positions(arm, q)[:, -1]
        inside = np.nonzero(np.all((flange >= region_lo) & (flange <= region_hi), axis=1))[0]
        if inside.size:
            ok = inside[~checker.in_collision(q[inside])]
            if ok.size:
                return q[ok[0]]
    return None


# ---------------------------------------------------------------------------- planning


@dataclass(frozen=True, eq=False)
class MotionResult:
    """One planning query. ``path`` (W, n) joint waypoints [rad] when ``status == "ok"``,
    else (0, n). ``plan_time_s`` covers planning and simplification; ``checks`` counts the
    configurations the planner tested; ``vertices`` is the simplified path's vertex count."""

    status: str
    path: np.ndarray
    plan_time_s: float = 0.0
    checks: int = 0
    vertices: int = 0
    start_region: str = ""
    goal_region: str = ""
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def interpolate_waypoints(vertices: np.ndarray, count: int) -> np.ndarray:
    """(count, n) waypoints along a piecewise-linear joint path (V, n): every vertex is kept
    and count - V states are spread over the segments in proportion to their length, so the
    straight segments between waypoints stay on the path. With V > count, the path is
    resampled at ``count`` equal arc-length steps instead (corners are then cut)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    v = len(vertices)
    seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    if v > count or seg.sum() == 0.0:
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        s = np.linspace(0.0, cum[-1], count)
        return np.stack([np.interp(s, cum, vertices[:, j]) for j in range(vertices.shape[1])], axis=1)
    extra = count - v
    share = seg / seg.sum() * extra
    add = np.floor(share).astype(int)
    rest = extra - add.sum()
    add[np.argsort(-(share - add), kind="stable")[:rest]] += 1  # largest remainders
    out = [vertices[:1]]
    for i, k in enumerate(add):
        s = np.arange(1, k + 2)[:, None] / (k + 1)
        out.append(vertices[i] + s * (vertices[i + 1] - vertices[i]))
    return np.concatenate(out, axis=0)


def _state_values(state, n: int) -> np.ndarray:
    return np.array([state[i] for i in range(n)])


def plan_motion(checker: ArmCollisionChecker, start: np.ndarray, goal: np.ndarray, *, seed: int,
                planner: str = "rrtconnect", waypoints: int = 25, time_limit_s: float = 20.0,
                max_checks: int = 100_000, resolution: float = 0.04, recheck_resolution: float = 0.005,
                simplify: bool = True) -> MotionResult:
    """Plan a collision-free joint-space motion from ``start`` to ``goal`` (n,) [rad].

    ``seed`` (>= 1) seeds OMPL's random numbers, so a query that ends by finding a path or
    by spending ``max_checks`` is reproducible; ``time_limit_s`` is a safety net (status
    "timeout"). Motions are checked at ``resolution`` [rad] per joint while planning and
    rechecked at ``recheck_resolution`` after interpolation to ``waypoints`` states.
    """
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    arm = checker.arm
    n = arm.dof
    if planner not in PLANNERS:
        raise InputError("planner", planner, f"must be one of {PLANNERS}")
    if isinstance(waypoints, bool) or not isinstance(waypoints, (int, np.integer)) or waypoints < 2:
        raise InputError("waypoints", waypoints, "must be an integer >= 2")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 1 <= seed < 2**32:
        raise InputError("seed", seed, "must be an integer in [1, 2**32)")
    for name, value in (("time_limit_s", time_limit_s), ("resolution", resolution),
                        ("recheck_resolution", recheck_resolution)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise InputError(name, value, "must be > 0")
    start = check_configurations(arm, start, "start")
    goal = check_configurations(arm, goal, "goal")
    empty = np.zeros((0, n))
    lower, upper = arm.planning_limits()
    for name, q in (("start", start), ("goal", goal)):
        if checker.in_collision(q)[0] or np.any(q < lower) or np.any(q > upper):
            return MotionResult(f"invalid_{name}", empty)

    count = [0]

    def valid(state) -> bool:
        count[0] += 1
        return not checker.in_collision(_state_values(state, n))[0]

    class Motions(ob.MotionValidator):
        """Checks a whole straight motion in one vectorised call (s1 is known valid)."""

        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 (OMPL's name)
            a, b = _state_values(s1, n), _state_values(s2, n)
            steps = max(1, int(math.ceil(float(np.max(np.abs(b - a))) / resolution)))
            count[0] += steps
            s = np.arange(1, steps + 1)[:, None] / steps
            return not bool(np.any(checker.in_collision(a + s * (b - a))))

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LogLevel.LOG_NONE)  # reseeding logs an error after the first query
    try:
        ou.RNG.setSeed(int(seed))
        space = ob.RealVectorStateSpace(n)
        bounds = ob.RealVectorBounds(n)
        for i in range(n):
            bounds.setLow(i, float(lower[i]))
            bounds.setHigh(i, float(upper[i]))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        setup.setStateValidityChecker(valid)
        si = setup.getSpaceInformation()
        validator = Motions(si)
        si.setMotionValidator(validator)
        s0, s1 = si.allocState(), si.allocState()
        for i in range(n):
            s0[i], s1[i] = float(start[i]), float(goal[i])
        setup.setStartAndGoalStates(s0, s1)
        setup.setPlanner(og.RRTConnect(si) if planner == "rrtconnect" else og.RRT(si))
        t0 = time.perf_counter()
        budget = ob.PlannerTerminationCondition(lambda: count[0] >= max_checks)
        ptc = ob.plannerOrTerminationCondition(budget, ob.timedPlannerTerminationCondition(float(time_limit_s)))
        status = setup.solve(ptc)
        solved = status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION and setup.haveExactSolutionPath()
        if not solved:
            elapsed = time.perf_counter() - t0
            why = "no_path" if count[0] >= max_checks or elapsed < time_limit_s else "timeout"
            return MotionResult(why, empty, elapsed, count[0])
        if simplify:
            setup.simplifySolution()
        path = setup.getSolutionPath()
        vertices = np.array([_state_values(path.getState(i), n) for i in range(path.getStateCount())])
        elapsed = time.perf_counter() - t0
    finally:
        ou.setLogLevel(level)

    qs = interpolate_waypoints(vertices, int(waypoints))
    qs[0], qs[-1] = start, goal
    # independent recheck: every waypoint and every straight segment, finer than planning
    if np.any(checker.in_collision(qs)) or any(
        checker.segment_in_collision(qs[i], qs[i + 1], recheck_resolution) for i in range(len(qs) - 1)
    ):
        return MotionResult("recheck_failed", empty, elapsed, count[0], len(vertices))
    return MotionResult("ok", qs, elapsed, count[0], len(vertices))


def plan_scene_motion(arm: ArmSpec | str, scene: ArmScene, rng: np.random.Generator, *, tries: int = 4,
                      **planning) -> MotionResult:
    """Draw a start and a goal with their flanges in two different regions of ``scene`` and
    plan between them (:func:`plan_motion` keyword arguments pass through). Up to ``tries``
    region pairs are drawn when no configuration is found in a region."""
    checker = ArmCollisionChecker(arm, scene)
    names = scene.region_names
    if len(names) < 2:
        raise InputError("scene.region_names", names, "needs at least two regions")
    status = "no_start"
    for _ in range(tries):
        i, j = rng.choice(len(names), size=2, replace=False)
        start = sample_configuration(checker, scene.region_lo[i], scene.region_hi[i], rng)
        if start is None:
            status = "no_start"
            continue
        goal = sample_configuration(checker, scene.region_lo[j], scene.region_hi[j], rng)
        if goal is None:
            status = "no_goal"
            continue
        seed = int(rng.integers(1, 2**31 - 1))
        res = plan_motion(checker, start, goal, seed=seed, **planning)
        return MotionResult(res.status, res.path, res.plan_time_s, res.checks, res.vertices, names[i], names[j],
                            {"start": start.tolist(), "goal": goal.tolist()})
    return MotionResult(status, np.zeros((0, checker.arm.dof)))
