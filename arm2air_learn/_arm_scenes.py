"""Procedural arm scenes: box assemblies around an arm standing at the origin on the floor.

In the spirit of the training scenes of Neural MP (cubbies, shelves, bins, cabinets and
cluttered tables), each generator builds its assembly in a canonical frame, open towards
the arm base (-x), then turns it by a multiple of 90 degrees about z so that every box stays
axis-aligned. Besides the obstacle boxes, a scene lists *regions*: boxes of free space
("cubby cell 1", "in front", ...) in which a flange may be put, so that a start and a goal
in different regions make a motion that has to avoid the assembly.

Lengths are metres; the floor is the plane z = ``floor_z`` (not a box).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from arm2air_opt import InputError

__all__ = ["ArmScene", "SCENE_KINDS", "generate_arm_scene", "scene_point_cloud"]

SCENE_KINDS = ("cubby", "shelf", "open_box", "cabinet", "table_clutter")

# Keep every box out of this cylinder around the base column (radius [m]).
BASE_CLEARANCE_M = 0.2


def _boxes(value: object, field: str) -> np.ndarray:
    try:
        out = np.array(value, dtype=np.float64).reshape(-1, 3) if np.size(value) else np.zeros((0, 3))
    except (TypeError, ValueError):
        raise InputError(field, value, "must be numbers of shape (B, 3)") from None
    if not np.all(np.isfinite(out)):
        raise InputError(field, value, "must be finite")
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ArmScene:
    """Obstacle boxes ``lo``/``hi`` (B, 3) and free-space regions ``region_lo``/``region_hi``
    (R, 3) named by ``region_names``; ``kind`` is one of :data:`SCENE_KINDS` (or custom)."""

    kind: str
    lo: np.ndarray
    hi: np.ndarray
    region_lo: np.ndarray
    region_hi: np.ndarray
    region_names: tuple[str, ...]
    floor_z: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.kind, str):
            raise InputError("scene.kind", self.kind, "must be a string")
        lo, hi = _boxes(self.lo, "scene.lo"), _boxes(self.hi, "scene.hi")
        if lo.shape != hi.shape or np.any(hi < lo):
            raise InputError("scene.hi", hi.tolist(), "must match scene.lo in shape and be >= it")
        rlo, rhi = _boxes(self.region_lo, "scene.region_lo"), _boxes(self.region_hi, "scene.region_hi")
        names = tuple(self.region_names)
        if rlo.shape != rhi.shape or np.any(rhi <= rlo) or len(names) != len(rlo):
            raise InputError("scene.region_hi", rhi.tolist(), "must match region_lo and region_names and exceed region_lo")
        for name, value in (("lo", lo), ("hi", hi), ("region_lo", rlo), ("region_hi", rhi), ("region_names", names)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "floor_z", float(self.floor_z))

    @property
    def n_boxes(self) -> int:
        return int(self.lo.shape[0])

    @property
    def name(self) -> str:
        return self.kind

    __hash__ = object.__hash__


class _Builder:
    """Collects boxes and regions in the canonical frame (assembly in front, along +x)."""

    def __init__(self) -> None:
        self.boxes: list[tuple[list[float], list[float]]] = []
        self.regions: list[tuple[list[float], list[float], str]] = []

    def box(self, lo, hi) -> None:
        self.boxes.append((list(lo), list(hi)))

    def region(self, lo, hi, name: str) -> None:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        lo[2] = max(lo[2], 0.05)  # the flange never sits on the floor
        if np.all(hi - lo > 0.02):
            self.regions.append((list(lo), list(hi), name))

    def build(self, kind: str, turns: int) -> ArmScene:
        lo, hi = _turn(np.array([b[0] for b in self.boxes]), np.array([b[1] for b in self.boxes]), turns)
        rlo, rhi = _turn(np.array([r[0] for r in self.regions]), np.array([r[1] for r in self.regions]), turns)
        return ArmScene(kind, lo, hi, rlo, rhi, tuple(r[2] for r in self.regions))


def _turn(lo: np.ndarray, hi: np.ndarray, turns: int) -> tuple[np.ndarray, np.ndarray]:
    """Boxes turned by ``turns`` x 90 degrees about z (still axis-aligned)."""
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][turns % 4]
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    a, b = lo @ rot.T, hi @ rot.T
    return np.minimum(a, b), np.maximum(a, b)


def _frame(bld: _Builder, x0, y0, z0, depth, width, height, t, faces=("back", "left", "right", "bottom", "top")):
    """An open-front carcass: the front plane is x = x0, y in y0 +- width/2, z in [z0, z0+height]."""
    y1, y2, x1, z1 = y0 - width / 2, y0 + width / 2, x0 + depth, z0 + height
    parts = {
        "back": ([x1 - t, y1, z0], [x1, y2, z1]),
        "left": ([x0, y1, z0], [x1, y1 + t, z1]),
        "right": ([x0, y2 - t, z0], [x1, y2, z1]),
        "bottom": ([x0, y1, z0], [x1, y2, z0 + t]),
        "top": ([x0, y1, z1 - t], [x1, y2, z1]),
    }
    for face in faces:
        bld.box(*parts[face])


def _cubby(rng: np.random.Generator, s: float) -> _Builder:
    bld = _Builder()
    x0 = rng.uniform(0.35, 0.55) * s
    depth, width, height = rng.uniform(0.25, 0.38), rng.uniform(0.5, 0.9), rng.uniform(0.4, 0.7)
    t, z0, y0 = rng.uniform(0.015, 0.03), rng.uniform(0.0, 0.35) * s, rng.uniform(-0.15, 0.15)
    cols = int(rng.integers(1, 1 + max(1, min(3, int(width // 0.22)))))
    rows = int(rng.integers(1, 1 + max(1, min(3, int(height // 0.2)))))
    _frame(bld, x0, y0, z0, depth, width, height, t)
    if z0 > 0.02:  # a pedestal, set back from the front
        bld.box([x0 + 0.05, y0 - width / 2 + 0.05, 0.0], [x0 + depth, y0 + width / 2 - 0.05, z0])
    ys = y0 - width / 2 + width * np.arange(cols + 1) / cols
    zs = z0 + height * np.arange(rows + 1) / rows
    for y in ys[1:-1]:
        bld.box([x0, y - t / 2, z0], [x0 + depth, y + t / 2, z0 + height])
    for z in zs[1:-1]:
        bld.box([x0, y0 - width / 2, z - t / 2], [x0 + depth, y0 + width / 2, z + t / 2])
    m = 0.045  # keep the flange this far from the walls of a cell
    for i in range(cols):
        for j in range(rows):
            bld.region([x0 + 0.03, ys[i] + m, zs[j] + m], [x0 + depth - t - m, ys[i + 1] - m, zs[j + 1] - m],
                       f"cell {j * cols + i}")
    bld.region([min(0.25, x0 - 0.15), y0 - width / 2, z0], [x0 - 0.08, y0 + width / 2, z0 + height + 0.2], "in front")
    return bld


def _shelf(rng: np.random.Generator, s: float) -> _Builder:
    bld = _Builder()
    x0 = rng.uniform(0.35, 0.55) * s
    depth, width, height = rng.uniform(0.25, 0.4), rng.uniform(0.6, 1.1), rng.uniform(0.7, 1.2)
    t, y0 = rng.uniform(0.015, 0.03), rng.uniform(-0.2, 0.2)
    levels = int(rng.integers(2, 5))
    faces = ("left", "right", "top") + (("back",) if rng.random() < 0.6 else ())
    _frame(bld, x0, y0, 0.0, depth, width, height, t, faces)
    zs = np.sort(rng.uniform(0.12, height - 0.2, levels))
    zs = zs[np.concatenate([[True], np.diff(zs) > 0.15])]
    for z in zs:
        bld.box([x0, y0 - width / 2, z - t], [x0 + depth, y0 + width / 2, z])
    bounds = np.concatenate([zs, [height - t]])
    for j in range(len(zs)):
        bld.region([x0 + 0.03, y0 - width / 2 + 0.05, bounds[j] + 0.04],
                   [x0 + depth - 0.06, y0 + width / 2 - 0.05, bounds[j + 1] - 0.05], f"level {j}")
    bld.region([min(0.25, x0 - 0.15), y0 - width / 2, 0.1], [x0 - 0.08, y0 + width / 2, height], "in front")
    return bld


def _open_box(rng: np.random.Generator, s: float) -> _Builder:
    bld = _Builder()
    n_bins = int(rng.integers(1, 3))
    x0 = rng.uniform(0.3, 0.45) * s
    for k in range(n_bins):
        dx, dy, h = rng.uniform(0.25, 0.4), rng.uniform(0.25, 0.4), rng.uniform(0.12, 0.3)
        t, z0 = rng.uniform(0.01, 0.02), rng.uniform(0.0, 0.3) * s
        y0 = (0.0 if n_bins == 1 else (-1) ** k * (dy / 2 + rng.uniform(0.03, 0.12))) + rng.uniform(-0.1, 0.1)
        y1, y2 = y0 - dy / 2, y0 + dy / 2
        bld.box([x0, y1, z0], [x0 + dx, y2, z0 + t])  # floor of the bin
        bld.box([x0, y1, z0], [x0 + t, y2, z0 + h])
        bld.box([x0 + dx - t, y1, z0], [x0 + dx, y2, z0 + h])
        bld.box([x0, y1, z0], [x0 + dx, y1 + t, z0 + h])
        bld.box([x0, y2 - t, z0], [x0 + dx, y2, z0 + h])
        if z0 > 0.02:
            bld.box([x0 + 0.03, y1 + 0.03, 0.0], [x0 + dx - 0.03, y2 - 0.03, z0])
        m = 0.04
        bld.region([x0 + t + m, y1 + t + m, z0 + t + 0.03], [x0 + dx - t - m, y2 - t - m, z0 + h - 0.01], f"bin {k}")
        bld.region([x0, y1, z0 + h + 0.08], [x0 + dx, y2, z0 + h + 0.35], f"above bin {k}")
    return bld


def _cabinet(rng: np.random.Generator, s: float) -> _Builder:
    bld = _Builder()
    x0 = rng.uniform(0.35, 0.55) * s
    depth, width, height = rng.uniform(0.25, 0.35), rng.uniform(0.5, 0.9), rng.uniform(0.3, 0.5)
    t, y0, z0 = rng.uniform(0.015, 0.03), rng.uniform(-0.2, 0.2), rng.uniform(0.45, 0.75)
    _frame(bld, x0, y0, z0, depth, width, height, t)
    inner = [z0, z0 + height]
    if rng.random() < 0.5:
        zm = z0 + height * rng.uniform(0.4, 0.6)
        bld.box([x0, y0 - width / 2, zm - t / 2], [x0 + depth, y0 + width / 2, zm + t / 2])
        inner = [z0, zm, z0 + height]
    if rng.random() < 0.5:  # a door swung open by 90 degrees, on one side
        side = 1 if rng.random() < 0.5 else -1
        yd = y0 + side * width / 2
        dw = width * rng.uniform(0.4, 0.6)
        bld.box([x0 - dw, min(yd, yd + side * t), z0], [x0, max(yd, yd + side * t), z0 + height])
    counter = rng.uniform(0.0, 0.25)  # a counter below the cabinet (0: none)
    if counter > 0.05:
        bld.box([x0 - 0.05, y0 - width / 2, 0.0], [x0 + depth, y0 + width / 2, counter])
    m = 0.045
    for j in range(len(inner) - 1):
        bld.region([x0 + 0.03, y0 - width / 2 + t + m, inner[j] + t + m],
                   [x0 + depth - t - m, y0 + width / 2 - t - m, inner[j + 1] - t - m], f"shelf {j}")
    bld.region([x0 - 0.1, y0 - width / 2, max(counter, 0.0) + 0.08], [x0 + depth, y0 + width / 2, z0 - 0.08], "below")
    bld.region([min(0.25, x0 - 0.15), y0 - width / 2, 0.2], [x0 - 0.08, y0 + width / 2, z0 + height], "in front")
    return bld


def _table_clutter(rng: np.random.Generator, s: float) -> _Builder:
    bld = _Builder()
    x0, depth, width = rng.uniform(0.25, 0.35) * s, rng.uniform(0.5, 0.8), rng.uniform(0.8, 1.4)
    top = rng.uniform(0.0, 0.3)
    if top > 0.02:
        bld.box([x0, -width / 2, 0.0], [x0 + depth, width / 2, top])
    top = max(top, 0.0)
    for _ in range(int(rng.integers(3, 9))):
        size = [rng.uniform(0.04, 0.15), rng.uniform(0.04, 0.15), rng.uniform(0.05, 0.3)]
        c = [rng.uniform(x0 + 0.05, x0 + min(depth, 0.6 * s)), rng.uniform(-0.45, 0.45) * width]
        bld.box([c[0] - size[0] / 2, c[1] - size[1] / 2, top], [c[0] + size[0] / 2, c[1] + size[1] / 2, top + size[2]])
    band = [top + 0.04, top + 0.3]
    bld.region([x0, 0.05, band[0]], [x0 + 0.55 * s, width / 2, band[1]], "left")
    bld.region([x0, -width / 2, band[0]], [x0 + 0.55 * s, -0.05, band[1]], "right")
    bld.region([x0 + 0.3 * s, -0.25, band[0]], [x0 + 0.65 * s, 0.25, band[1]], "far")
    return bld


_GENERATORS = {"cubby": _cubby, "shelf": _shelf, "open_box": _open_box, "cabinet": _cabinet,
               "table_clutter": _table_clutter}


def generate_arm_scene(kind: str, rng: np.random.Generator, reach: float = 0.855) -> ArmScene:
    """A random scene of ``kind`` (one of :data:`SCENE_KINDS`) for an arm of ``reach`` [m]
    standing at the origin; distances to the assembly scale with the reach."""
    if kind not in _GENERATORS:
        raise InputError("scene_kind", kind, f"must be one of {SCENE_KINDS}")
    if not isinstance(rng, np.random.Generator):
        raise InputError("rng", rng, "must be a numpy.random.Generator")
    if isinstance(reach, bool) or not isinstance(reach, (int, float)) or not 0.2 <= reach <= 5.0:
        raise InputError("reach", reach, "must be a length in [0.2, 5] m")
    bld = _GENERATORS[kind](rng, float(reach) / 0.855)
    return bld.build(kind, int(rng.integers(4)))


def scene_point_cloud(scene: ArmScene, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points drawn uniformly by area on the surfaces of the scene's boxes [m].

    A scene without boxes gives an empty (0, 3) array.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0:
        raise InputError("n", n, "must be a positive integer")
    if scene.n_boxes == 0:
        return np.zeros((0, 3))
    size = scene.hi - scene.lo  # (B, 3)
    # faces normal to axis k: two per box, area = product of the other two sides
    area = np.stack([size[:, 1] * size[:, 2], size[:, 0] * size[:, 2], size[:, 0] * size[:, 1]], axis=1)
    weights = np.repeat(area.ravel(), 2)  # (B * 3 * 2,) as (box, axis, side)
    if weights.sum() <= 0.0:
        weights = np.ones_like(weights)
    pick = rng.choice(weights.size, size=int(n), p=weights / weights.sum())
    box, axis, side = pick // 6, (pick // 2) % 3, pick % 2
    pts = scene.lo[box] + rng.random((int(n), 3)) * size[box]
    rows = np.arange(int(n))
    pts[rows, axis] = np.where(side == 0, scene.lo[box, axis], scene.hi[box, axis])
    return pts
