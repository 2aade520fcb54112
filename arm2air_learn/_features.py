"""Model inputs in a normalised task frame, for city scenarios and robot-arm scenes alike.

Task frame: origin at the start-goal midpoint c (gateway-target, or base-flange), x along the
horizontal start-goal direction u (world x when the goal lies straight above the start),
y = e_z x u, z the world vertical. Lengths are divided by L = half the diagonal of the
workspace box: a property of the map, not of the endpoints, so an obstacle keeps its size
in task units across the tasks of one map scale, and every point of the box lies within
unit distance of the box centre.

    p_task = R (p - c) / L          R: rows (u, v, e_z)

The model's bounded output a in [-1, 1]^3 is read in the task frame inside the smallest
task-aligned box around the feasible box F = workspace x-y range x corridor, and then
clipped to F in world axes (a no-op when the start-goal axis is axis-aligned; it trims
the corners otherwise). So every predicted relay lies in the workspace and the corridor.

numpy here; :func:`collate` builds torch tensors (torch is imported there only).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from numbers import Integral, Real
from typing import TYPE_CHECKING

import numpy as np

import arm2air_opt as ao
from arm2air_opt import InputError

if TYPE_CHECKING:  # annotations only: the numpy side imports without torch
    import torch

__all__ = [
    "EXTRA_FIELDS", "GLOBAL_DIM", "N_POINTS", "SCENE_FIELDS", "TaskInput", "TaskFeatures", "TaskBatch",
    "task_from_scenario", "task_from_boxes", "box_point_cloud", "scene_features",
    "features_from_scenario", "to_world", "to_output", "collate", "mirrored",
]

N_POINTS = 96
# Named scalars of a task beyond its geometry, in this order in ``TaskInput.extras``
# (metres, counts, fractions; arm scenes fill what applies and leave the rest 0).
EXTRA_FIELDS = ("r_max", "d_safe", "n_obstacles", "footprint_fraction", "mean_height", "max_height")
# The global scene vector, slot by slot (task frame; lengths / L; heights as task z).
SCENE_FIELDS = (
    "start_x", "start_y", "start_z", "goal_x", "goal_y", "goal_z",
    "out_center_x", "out_center_y", "out_center_z", "out_half_x", "out_half_y", "out_half_z",  # z: corridor
    "box_z_lo", "box_z_hi", "relays_over_10", "horizontal_span",
    "r_max", "d_safe", "log_obstacle_count", "footprint_fraction", "mean_height", "max_height",
)
GLOBAL_DIM = len(SCENE_FIELDS)
_RELAY_SCALE = 10.0          # relay counts enter as N / 10
_COUNT_SCALE = np.log1p(100.0)  # obstacle counts enter as log(1 + n) / log(101)


@dataclass(frozen=True, eq=False)
class TaskInput:
    """One task, in world metres, whatever the domain.

    ``start``/``goal`` (3,): gateway and target, or arm base and flange. ``lo``/``hi`` (3,):
    the workspace box; ``z_lo``/``z_hi``: the altitude corridor (clipped to the box).
    ``cloud`` (P, 3): obstacle surface points (P may be 0). ``prior`` (n_relays+2, 3): the
    aligned source chain, endpoints included. ``extras``: a mapping over
    :data:`EXTRA_FIELDS` (missing names are 0) or an array in that order.
    """

    start: np.ndarray
    goal: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    z_lo: float
    z_hi: float
    cloud: np.ndarray
    prior: np.ndarray
    n_relays: int
    extras: np.ndarray

    def __post_init__(self) -> None:
        for name in ("start", "goal", "lo", "hi"):
            object.__setattr__(self, name, _array(getattr(self, name), name, (3,)))
        if np.any(self.hi <= self.lo):
            raise InputError("hi", self.hi.tolist(), f"must exceed lo {self.lo.tolist()} on every axis")
        z_lo, z_hi = _real(self.z_lo, "z_lo"), _real(self.z_hi, "z_hi")
        if not max(z_lo, self.lo[2]) < min(z_hi, self.hi[2]):
            raise InputError("z_lo", [z_lo, z_hi], f"the corridor must overlap the box heights "
                             f"[{self.lo[2]}, {self.hi[2]}] with positive thickness")
        object.__setattr__(self, "z_lo", z_lo)
        object.__setattr__(self, "z_hi", z_hi)
        if isinstance(self.n_relays, bool) or not isinstance(self.n_relays, Integral) or self.n_relays < 1:
            raise InputError("n_relays", self.n_relays, "must be an integer >= 1")
        object.__setattr__(self, "n_relays", int(self.n_relays))
        object.__setattr__(self, "cloud", _array(self.cloud, "cloud", (None, 3)))
        object.__setattr__(self, "prior", _array(self.prior, "prior", (self.n_relays + 2, 3)))
        object.__setattr__(self, "extras", _extras(self.extras))

    @property
    def feasible_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of F: the box's x-y range times the corridor (clipped to the box)."""
        lo, hi = self.lo.copy(), self.hi.copy()
        lo[2], hi[2] = max(self.z_lo, self.lo[2]), min(self.z_hi, self.hi[2])
        return lo, hi


@dataclass(frozen=True, eq=False)
class TaskFeatures:
    """Model inputs of one task (task frame, lengths / L) and the map back to the world.

    ``scene`` (GLOBAL_DIM,) laid out as :data:`SCENE_FIELDS`; ``cloud`` (P, 3) with ``cloud_valid`` (P,) (padding rows are 0
    and invalid); ``skeleton`` (N+2, 3) the prior chain in the task frame. ``origin`` (3,),
    ``rotation`` (3, 3) (rows: task axes in world), ``scale`` L (m); ``out_center`` and
    ``out_half`` (3,) the output box in task units; ``lo``/``hi`` (3,) the feasible box F.
    """

    scene: np.ndarray
    cloud: np.ndarray
    cloud_valid: np.ndarray
    skeleton: np.ndarray
    n_relays: int
    origin: np.ndarray
    rotation: np.ndarray
    scale: float
    out_center: np.ndarray
    out_half: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


# -------------------------------------------------------------------------- task builders

def task_from_scenario(scenario: ao.Scenario, prior, *, rng: np.random.Generator,
                       n_points: int = N_POINTS) -> TaskInput:
    """A city task: ``prior`` (N+2, 3) or (N, 3) metres; the cloud from
    :func:`arm2air_opt.obstacle_point_cloud` (``n_points`` points, drawn by ``rng``)."""
    ws = scenario.workspace
    cloud = ao.obstacle_point_cloud(scenario, n_points, rng=rng)
    lows, highs = _building_boxes(scenario)
    return TaskInput(
        start=scenario.gateway, goal=scenario.target, lo=ws.min, hi=ws.max, z_lo=ws.z_min, z_hi=ws.z_max,
        cloud=cloud, prior=ao.as_chain(scenario, prior), n_relays=scenario.relays,
        extras=_box_extras(lows, highs, ws.min, ws.max, r_max=scenario.r_max, d_safe=scenario.d_safe),
    )


def task_from_boxes(start, goal, lo, hi, z_lo: float, z_hi: float, boxes_min, boxes_max, prior, *,
                    rng: np.random.Generator, n_points: int = N_POINTS, r_max: float = 0.0,
                    d_safe: float = 0.0) -> TaskInput:
    """A task whose obstacles are axis-aligned boxes (B, 3) min/max, e.g. an arm scene:
    base as start, flange as goal, the arm's reachable box as workspace, its vertical
    range as corridor, ``prior`` the (N+2, 3) source chain. The cloud is drawn by
    :func:`box_point_cloud`."""
    bmin = _array(boxes_min, "boxes_min", (None, 3))
    bmax = _array(boxes_max, "boxes_max", (len(bmin), 3))
    prior = np.asarray(prior, dtype=np.float64)
    cloud = box_point_cloud(bmin, bmax, n_points, rng=rng)
    return TaskInput(start=start, goal=goal, lo=lo, hi=hi, z_lo=z_lo, z_hi=z_hi, cloud=cloud, prior=prior,
                     n_relays=len(prior) - 2,
                     extras=_box_extras(bmin, bmax, np.asarray(lo, float), np.asarray(hi, float),
                                        r_max=r_max, d_safe=d_safe))


def box_point_cloud(boxes_min, boxes_max, n_points: int = N_POINTS, *, rng: np.random.Generator) -> np.ndarray:
    """(n_points, 3) points on the surfaces of boxes (bottom faces excluded), uniform by
    area and thinned by farthest-point sampling as :func:`arm2air_opt.obstacle_point_cloud`
    does; (0, 3) without boxes."""
    bmin = _array(boxes_min, "boxes_min", (None, 3))
    bmax = _array(boxes_max, "boxes_max", (len(bmin), 3))
    if np.any(bmax <= bmin):
        raise InputError("boxes_max", bmax.tolist(), "must exceed boxes_min on every axis")
    if isinstance(n_points, bool) or not isinstance(n_points, Integral) or n_points < 1:
        raise InputError("n_points", n_points, "must be an integer >= 1")
    if len(bmin) == 0:
        return np.zeros((0, 3))
    size = bmax - bmin                                                     # (B, 3)
    # faces: top (normal +z), then +-x and +-y; axis held fixed and its value per face
    fixed = np.array([2, 0, 0, 1, 1])
    at_max = np.array([True, True, False, True, False])
    area = np.stack([size[:, 0] * size[:, 1], size[:, 1] * size[:, 2], size[:, 1] * size[:, 2],
                     size[:, 0] * size[:, 2], size[:, 0] * size[:, 2]], axis=1)  # (B, 5)
    n_draw = 16 * n_points
    pick = rng.choice(area.size, size=n_draw, p=(area / area.sum()).ravel())
    box, face = np.divmod(pick, 5)                                          # (n_draw,)
    pts = bmin[box] + rng.random((n_draw, 3)) * size[box]                   # (n_draw, 3)
    axis = fixed[face]
    pts[np.arange(n_draw), axis] = np.where(at_max[face], bmax[box, axis], bmin[box, axis])
    chosen = [int(rng.integers(n_draw))]
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    for _ in range(n_points - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[-1]], axis=1))
    return pts[chosen]


# ------------------------------------------------------------------------------- features

def scene_features(task: TaskInput, n_points: int = N_POINTS) -> TaskFeatures:
    """Normalised model inputs of one task (see the module docstring for the frame)."""
    if not isinstance(task, TaskInput):
        raise InputError("task", type(task).__name__, "must be a TaskInput")
    if len(task.cloud) > n_points:
        raise InputError("cloud", task.cloud.shape, f"has more than n_points={n_points} points")
    origin, rot, scale = _task_frame(task)
    lo, hi = task.feasible_box

    def to_task(p):                                                         # (..., 3) world -> task
        return (np.asarray(p) - origin) @ rot.T / scale

    corners = np.array(np.meshgrid(*zip(lo, hi), indexing="ij")).reshape(3, -1).T  # (8, 3)
    c_task = to_task(corners)                                               # (8, 3)
    out_center = 0.5 * (c_task.max(0) + c_task.min(0))                      # (3,)
    out_half = 0.5 * (c_task.max(0) - c_task.min(0))                        # (3,)
    cloud = np.zeros((n_points, 3))
    valid = np.zeros(n_points, dtype=bool)
    cloud[: len(task.cloud)] = to_task(task.cloud)
    valid[: len(task.cloud)] = True
    ex = task.extras
    span = np.hypot(*(task.goal[:2] - task.start[:2])) / scale
    scene = np.concatenate([
        to_task(task.start), to_task(task.goal), out_center, out_half,                 # 12
        (np.array([task.lo[2], task.hi[2]]) - origin[2]) / scale,                     # 2
        [task.n_relays / _RELAY_SCALE, span],                                         # 2
        [ex[0] / scale, ex[1] / scale, np.log1p(max(ex[2], 0.0)) / _COUNT_SCALE, ex[3]],  # 4
        (ex[4:6] - origin[2]) / scale,                                                # 2
    ])
    return TaskFeatures(scene=scene, cloud=cloud, cloud_valid=valid, skeleton=to_task(task.prior),
                        n_relays=task.n_relays, origin=origin, rotation=rot, scale=scale,
                        out_center=out_center, out_half=out_half, lo=lo, hi=hi)


def features_from_scenario(scenario: ao.Scenario, prior, *, rng: np.random.Generator,
                           n_points: int = N_POINTS) -> TaskFeatures:
    return scene_features(task_from_scenario(scenario, prior, rng=rng, n_points=n_points), n_points)


_MIRROR_SCENE_SLOTS = [SCENE_FIELDS.index(n) for n in ("start_y", "goal_y", "out_center_y")]


def mirrored(feats: TaskFeatures) -> TaskFeatures:
    """The same task seen in its mirror image across the vertical plane through start and
    goal: every task-frame y changes sign, and so does the frame's second axis, so that the
    world (teacher, feasible box, the map back to it) is unchanged. The map is the mirror of
    the world; its optimum the mirror of the optimum. An exact augmentation."""
    scene = feats.scene.copy()
    scene[_MIRROR_SCENE_SLOTS] *= -1.0
    flip = np.array([1.0, -1.0, 1.0])
    rotation = feats.rotation.copy()
    rotation[1] *= -1.0
    return TaskFeatures(scene=scene, cloud=feats.cloud * flip, cloud_valid=feats.cloud_valid,
                        skeleton=feats.skeleton * flip, n_relays=feats.n_relays, origin=feats.origin,
                        rotation=rotation, scale=feats.scale, out_center=feats.out_center * flip,
                        out_half=feats.out_half, lo=feats.lo, hi=feats.hi)


def to_world(a, feats: TaskFeatures) -> np.ndarray:
    """Bounded model output (..., 3) in [-1, 1] -> world metres in the feasible box F."""
    task = feats.out_center + np.asarray(a, dtype=np.float64) * feats.out_half   # (..., 3)
    world = feats.origin + feats.scale * task @ feats.rotation                    # (..., 3)
    return np.clip(world, feats.lo, feats.hi)


def to_output(x, feats: TaskFeatures) -> np.ndarray:
    """World points (..., 3) -> output coordinates in [-1, 1] (inverse of :func:`to_world`
    inside F; points outside the output box are clipped onto it)."""
    task = (np.asarray(x, dtype=np.float64) - feats.origin) @ feats.rotation.T / feats.scale
    return np.clip((task - feats.out_center) / feats.out_half, -1.0, 1.0)


def _task_frame(task: TaskInput) -> tuple[np.ndarray, np.ndarray, float]:
    origin = 0.5 * (task.start + task.goal)
    d = task.goal[:2] - task.start[:2]
    scale = 0.5 * float(np.linalg.norm(task.hi - task.lo))
    span = float(np.hypot(*d))
    u = d / span if span > 1e-9 * scale else np.array([1.0, 0.0])  # vertical start-goal: world x
    rot = np.array([[u[0], u[1], 0.0], [-u[1], u[0], 0.0], [0.0, 0.0, 1.0]])
    return origin, rot, scale


# -------------------------------------------------------------------------------- batches

@dataclass(frozen=True, eq=False)
class TaskBatch:
    """Stacked :class:`TaskFeatures` as float32 torch tensors (B tasks, Nb = max relays).

    ``scene`` (B, G); ``cloud`` (B, P, 3), ``cloud_valid`` (B, P); ``skeleton``
    (B, Nb+2, 3), ``skeleton_valid`` (B, Nb+2); ``relay_valid`` (B, Nb); ``n_relays`` (B,);
    frame: ``origin`` (B, 3), ``rotation`` (B, 3, 3), ``scale`` (B,), ``out_center``,
    ``out_half``, ``lo``, ``hi`` (B, 3); ``target`` (B, Nb, 3) world metres or None.
    """

    scene: "torch.Tensor"
    cloud: "torch.Tensor"
    cloud_valid: "torch.Tensor"
    skeleton: "torch.Tensor"
    skeleton_valid: "torch.Tensor"
    relay_valid: "torch.Tensor"
    n_relays: "torch.Tensor"
    origin: "torch.Tensor"
    rotation: "torch.Tensor"
    scale: "torch.Tensor"
    out_center: "torch.Tensor"
    out_half: "torch.Tensor"
    lo: "torch.Tensor"
    hi: "torch.Tensor"
    target: "torch.Tensor | None" = None

    def __len__(self) -> int:
        return int(self.scene.shape[0])

    def to(self, device) -> "TaskBatch":
        return TaskBatch(**{f.name: None if getattr(self, f.name) is None else getattr(self, f.name).to(device)
                            for f in fields(self)})


def collate(items: Sequence[TaskFeatures], targets: Sequence | None = None) -> TaskBatch:
    """Pad and stack tasks of any relay counts; ``targets``: one (N_b, 3) world array per task."""
    import torch

    items = list(items)
    if not items or not all(isinstance(f, TaskFeatures) for f in items):
        raise InputError("items", items, "must be a non-empty sequence of TaskFeatures")
    n_points = {len(f.cloud) for f in items}
    if len(n_points) != 1:
        raise InputError("items", sorted(n_points), "must all have the same number of cloud points")
    nb = max(f.n_relays for f in items)
    b = len(items)
    skel = np.zeros((b, nb + 2, 3))
    skel_valid = np.zeros((b, nb + 2), dtype=bool)
    relay_valid = np.zeros((b, nb), dtype=bool)
    for i, f in enumerate(items):
        skel[i, : f.n_relays + 2] = f.skeleton
        skel_valid[i, : f.n_relays + 2] = True
        relay_valid[i, : f.n_relays] = True
    target = None
    if targets is not None:
        targets = list(targets)
        if len(targets) != b:
            raise InputError("targets", len(targets), f"must hold one array per task ({b})")
        target = np.zeros((b, nb, 3))
        for i, (f, y) in enumerate(zip(items, targets)):
            target[i, : f.n_relays] = _array(y, f"targets[{i}]", (f.n_relays, 3))

    def stack(name):
        return np.stack([getattr(f, name) for f in items])

    def t32(x):
        return torch.as_tensor(np.asarray(x), dtype=torch.float32)

    return TaskBatch(
        scene=t32(stack("scene")), cloud=t32(stack("cloud")),
        cloud_valid=torch.as_tensor(stack("cloud_valid")), skeleton=t32(skel),
        skeleton_valid=torch.as_tensor(skel_valid), relay_valid=torch.as_tensor(relay_valid),
        n_relays=torch.as_tensor([f.n_relays for f in items], dtype=torch.long),
        origin=t32(stack("origin")), rotation=t32(stack("rotation")),
        scale=t32([f.scale for f in items]), out_center=t32(stack("out_center")),
        out_half=t32(stack("out_half")), lo=t32(stack("lo")), hi=t32(stack("hi")),
        target=None if target is None else t32(target),
    )


# ------------------------------------------------------------------------------- helpers

def _building_boxes(scenario: ao.Scenario) -> tuple[np.ndarray, np.ndarray]:
    if not scenario.buildings:
        return np.zeros((0, 3)), np.zeros((0, 3))
    # per building, the box of its parts' boxes (parts are packed in building order)
    obs = scenario.obstacles
    first = np.flatnonzero(np.r_[True, np.diff(obs.building_of_part) != 0])
    return np.minimum.reduceat(obs.aabb_min, first, axis=0), np.maximum.reduceat(obs.aabb_max, first, axis=0)


def _box_extras(lows, highs, lo, hi, *, r_max: float, d_safe: float) -> np.ndarray:
    """EXTRA_FIELDS from obstacle bounding boxes (B, 3): footprints are summed (overlaps
    counted twice, capped at 1) over the workspace's x-y area."""
    if len(lows) == 0:
        return np.array([r_max, d_safe, 0.0, 0.0, lo[2], lo[2]], dtype=np.float64)
    foot = np.prod(np.clip(highs[:, :2], lo[:2], hi[:2]) - np.clip(lows[:, :2], lo[:2], hi[:2]), axis=1)
    frac = min(float(foot.sum() / np.prod(hi[:2] - lo[:2])), 1.0)
    top = highs[:, 2]
    return np.array([r_max, d_safe, len(lows), frac, top.mean(), top.max()], dtype=np.float64)


def _extras(value) -> np.ndarray:
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(EXTRA_FIELDS))
        if unknown:
            raise InputError(f"extras.{unknown[0]}", value[unknown[0]], f"is not one of {EXTRA_FIELDS}")
        value = [value.get(name, 0.0) for name in EXTRA_FIELDS]
    return _array(value, "extras", (len(EXTRA_FIELDS),))


def _real(value, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(value):
        raise InputError(field, value, "must be a finite number")
    return float(value)


def _array(value, field: str, shape: tuple) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be an array of numbers") from None
    if arr.ndim != len(shape) or any(w is not None and g != w for g, w in zip(arr.shape, shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise InputError(field, arr.shape, f"must have shape {want}")
    if not np.all(np.isfinite(arr)):
        raise InputError(field, arr.tolist(), "must be finite")
    arr.setflags(write=False)
    return arr
