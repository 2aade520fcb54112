"""Seeded procedural 3D cities in five families, and the named splits of the paper.

A layout is drawn in base metres on a 30 m x 30 m square (1x) and then scaled: x and y by
``scale_h``, heights, the workspace height and the altitude corridor by ``scale_v``; r_max
and d_safe scale with ``scale_h``. The layout depends on (family, seed) only, so maps of one
seed at different scales share their horizontal geometry exactly (the 2D/3D search-burden
benchmark pairs them).

Every map is certified at the target-domain scale (3x horizontal, 2x vertical): the
straight gateway-target segment is blocked, and a chain of N relays exists (a verified
chain from :func:`grid_route_chain`: the free-grid route cut into line-of-sight hops). A
draw that fails is redrawn deterministically; the number of redraws is kept in
``provenance.attempt``.

The ``canyon`` family and its splits (``planning-test-hard``, ``comm-holdout-hard``) exist
because the other families are easier than the paper's maps: their certified chains are
nearly straight, with shorter longest hops than the paper's planning table implies. A canyon
map crosses the gateway-target line with walls of tall buildings (above the altitude
corridor), each with one street gap set off the line, alternately to either side, so every
chain zig-zags. Its settings (``_CANYON``) were selected by map statistics alone, never by a
method's result: those whose certified optimum comes closest to the paper's longest hop,
chain length and detour ratio, on seeds in no split (``docs/decisions.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._errors import ScenarioError
from .._validate import integer, positive, text
from ..planning._routes import grid_route_chain
from ..scene._channel import ChannelModel
from ..scene._geometry import LOS_TOL_M, Box, Building, segments_blocked
from ..scene._metrics import evaluate
from ..scene._scenario import MAX_BUILDINGS, MAX_RELAYS, Provenance, Scenario, Workspace

__all__ = ["FAMILIES", "SPLITS", "TARGET_SCALE", "SCALE_LIMITS", "generate_city", "split_specs", "split_scenarios"]

FAMILIES = ("uniform", "grid", "downtown", "highclutter", "canyon")  # append only: codes seed the draws
TARGET_SCALE = (3.0, 2.0)  # (horizontal, vertical): the paper's target domain
# Scales a map may be drawn at: 30 cm to 30 km sides, far beyond the studies' 1x-6x, and
# well inside the range where the paper channel of r_max = 4.5 m x scale_h is a float.
SCALE_LIMITS = (1e-2, 1e3)

_SIDE = 30.0               # base map side, m
_HEIGHT = 8.0              # base workspace height, m
_ALTITUDE = (1.5, 5.0)     # base altitude corridor, m
_R_MAX = 4.5               # base range, m (13.5 m at 3x: the paper's ~9.5 m hops fit in it)
_D_SAFE = 0.5              # base separation, m
_CLEAR = 2.0               # base radius kept free of buildings around gateway and target, m
_MAX_ATTEMPTS = 64
_FAMILY_CODE = {name: i for i, name in enumerate(FAMILIES)}


@dataclass(frozen=True)
class _Split:
    seeds: range
    families: tuple[str, ...]  # cycled over the seeds


SPLITS = {
    "train": _Split(range(10_000, 10_090), ("uniform", "grid", "downtown")),
    "val": _Split(range(20_000, 20_030), ("uniform", "grid", "downtown")),
    "planning-test": _Split(range(30_000, 30_009), ("highclutter",)),
    "comm-holdout": _Split(range(40_000, 40_030), ("downtown",)),
    # The hard splits: canyon maps (see the module docstring), seeds disjoint from the above.
    "planning-test-hard": _Split(range(50_000, 50_009), ("canyon",)),
    "comm-holdout-hard": _Split(range(60_000, 60_030), ("canyon",)),
}


def split_specs(split: str) -> list[tuple[str, int]]:
    """(family, seed) of every map of a named split; the splits' seeds are disjoint."""
    if split not in SPLITS:
        raise ScenarioError("split", split, f"must be one of {sorted(SPLITS)}")
    spec = SPLITS[split]
    return [(spec.families[i % len(spec.families)], seed) for i, seed in enumerate(spec.seeds)]


def split_scenarios(split: str, *, relays: int = 7, scale_h: float = TARGET_SCALE[0],
                    scale_v: float = TARGET_SCALE[1]) -> list[Scenario]:
    return [generate_city(family, seed, relays=relays, scale_h=scale_h, scale_v=scale_v, split=split)
            for family, seed in split_specs(split)]


def generate_city(family: str, seed: int, *, relays: int = 7, scale_h: float = TARGET_SCALE[0],
                  scale_v: float = TARGET_SCALE[1], split: str | None = None,
                  n_buildings: int | None = None) -> Scenario:
    """A certified map of ``family`` for ``seed`` (same arguments, same map, byte for byte).

    ``n_buildings`` overrides the building count of the scattered families (``uniform``,
    ``downtown``, ``highclutter``); beyond the family's usual count buildings get smaller.
    Bounds: ``relays <= MAX_RELAYS``, ``n_buildings <= MAX_BUILDINGS``, scales within
    ``SCALE_LIMITS``.
    """
    family = text(family, "family")
    if family not in FAMILIES:
        raise ScenarioError("family", family, f"must be one of {list(FAMILIES)}")
    seed = integer(seed, "seed", minimum=0)
    relays = integer(relays, "relays", minimum=1, maximum=MAX_RELAYS)
    scale_h, scale_v = _scale(scale_h, "scale_h"), _scale(scale_v, "scale_v")
    if n_buildings is not None:
        n_buildings = integer(n_buildings, "n_buildings", minimum=1, maximum=MAX_BUILDINGS)
        if family in ("grid", "canyon"):
            raise ScenarioError("n_buildings", n_buildings, f"the {family} family sets its own count")
    for attempt in range(_MAX_ATTEMPTS):
        layout = _draw_layout(family, seed, attempt, n_buildings)
        if n_buildings is not None and len(layout.buildings) != n_buildings:
            continue  # the requested count did not fit in this draw
        certified = _build(layout, family, seed, attempt, relays, *TARGET_SCALE, split)
        if _certify(certified):
            if (scale_h, scale_v) == TARGET_SCALE:
                return certified
            return _build(layout, family, seed, attempt, relays, scale_h, scale_v, split)
    raise ScenarioError("seed", seed, f"no certifiable {family} map in {_MAX_ATTEMPTS} draws")


def _scale(value: object, field: str) -> float:
    out = positive(value, field)
    if not SCALE_LIMITS[0] <= out <= SCALE_LIMITS[1]:
        raise ScenarioError(field, value, f"must lie in [{SCALE_LIMITS[0]:g}, {SCALE_LIMITS[1]:g}]")
    return out


@dataclass(frozen=True)
class _Layout:
    """Base-metre geometry: each building a list of boxes (lo, hi) as 3-tuples."""

    buildings: list[list[tuple[tuple[float, ...], tuple[float, ...]]]]
    gateway: tuple[float, float, float]
    target: tuple[float, float, float]


def _build(layout: _Layout, family, seed, attempt, relays, scale_h, scale_v, split) -> Scenario:
    scale = np.array([scale_h, scale_h, scale_v])
    buildings = tuple(
        Building(tuple(Box(np.multiply(lo, scale), np.multiply(hi, scale)) for lo, hi in parts), f"b{i}")
        for i, parts in enumerate(layout.buildings)
    )
    r_max = _R_MAX * scale_h
    return Scenario(
        gateway=np.multiply(layout.gateway, scale),
        target=np.multiply(layout.target, scale),
        buildings=buildings,
        workspace=Workspace([0.0, 0.0, 0.0], [_SIDE * scale_h, _SIDE * scale_h, _HEIGHT * scale_v],
                            _ALTITUDE[0] * scale_v, _ALTITUDE[1] * scale_v),
        relays=relays,
        r_max=r_max,
        d_safe=_D_SAFE * scale_h,
        channel=ChannelModel.paper(r_max_m=r_max),
        provenance=Provenance(family=family, seed=seed, scale_h=scale_h, scale_v=scale_v,
                              split=split, attempt=attempt),
    )


def _certify(scn: Scenario) -> bool:
    blocked, _ = segments_blocked(scn.gateway[None], scn.target[None], scn.obstacles, LOS_TOL_M - scn.clearance_m)
    if len(blocked) == 0:
        return False
    chain, _, _ = grid_route_chain(scn)
    return chain is not None and evaluate(scn, chain).feasible


# ---------------------------------------------------------------- layouts (base metres)

def _draw_layout(family: str, seed: int, attempt: int, n_buildings: int | None) -> _Layout:
    rng = np.random.default_rng(np.random.SeedSequence([seed, _FAMILY_CODE[family], attempt]))
    z_lo, z_hi = _ALTITUDE
    gateway = (0.15 * _SIDE, rng.uniform(0.4, 0.6) * _SIDE, z_lo)
    target = (0.85 * _SIDE, rng.uniform(0.4, 0.6) * _SIDE, rng.uniform(z_lo + 0.25 * (z_hi - z_lo), z_hi - 0.25 * (z_hi - z_lo)))
    keep_clear = [np.array(gateway[:2]), np.array(target[:2])]
    draw = {"uniform": _uniform, "grid": _grid, "downtown": _downtown, "highclutter": _highclutter,
            "canyon": _canyon}[family]
    return _Layout(draw(rng, keep_clear, n_buildings), gateway, target)


def _tall(rng) -> float:
    return rng.uniform(_ALTITUDE[1] + 0.5, _HEIGHT)


def _low(rng) -> float:
    return rng.uniform(0.8, _ALTITUDE[1] - 1.5)


def _scattered(rng, keep_clear, count, typical, side_range, gap, low_fraction, centre=None, spread=None):
    """``count`` non-overlapping boxes (``gap`` apart), uniform or Gaussian about ``centre``.

    More buildings than the family's ``typical`` count are made smaller (sizes and gaps
    shrink by sqrt(typical / count)), so that a denser city still fits.
    """
    shrink = min(1.0, float(np.sqrt(typical / count)))
    side_range, gap = (side_range[0] * shrink, side_range[1] * shrink), gap * shrink
    placed: list[tuple[float, float, float, float]] = []
    for _ in range(60 * count):
        if len(placed) == count:
            break
        w, d = rng.uniform(*side_range, size=2)
        if centre is None:
            cx, cy = rng.uniform(0.0, _SIDE, size=2)
        else:
            cx, cy = rng.normal(centre, spread)
        rect = (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)
        if _fits(rect, placed, gap, keep_clear):
            placed.append(rect)
    heights = [_low(rng) if rng.random() < low_fraction else _tall(rng) for _ in placed]
    return placed, heights


def _fits(rect, placed, gap, keep_clear) -> bool:
    x0, y0, x1, y1 = rect
    if x0 < 0 or y0 < 0 or x1 > _SIDE or y1 > _SIDE:
        return False
    for p in keep_clear:
        nearest = np.clip(p, [x0, y0], [x1, y1])
        if np.linalg.norm(nearest - p) < _CLEAR:
            return False
    return all(x0 >= q[2] + gap or x1 + gap <= q[0] or y0 >= q[3] + gap or y1 + gap <= q[1] for q in placed)


def _boxes(rects, heights):
    return [[((x0, y0, 0.0), (x1, y1, h))] for (x0, y0, x1, y1), h in zip(rects, heights)]


def _uniform(rng, keep_clear, n):
    rects, heights = _scattered(rng, keep_clear, n or int(rng.integers(14, 21)), 17, (2.0, 4.5), 1.2, 0.3)
    return _boxes(rects, heights)


def _highclutter(rng, keep_clear, n):
    rects, heights = _scattered(rng, keep_clear, n or int(rng.integers(38, 49)), 43, (1.5, 3.2), 0.9, 0.2)
    return _boxes(rects, heights)


def _downtown(rng, keep_clear, n):
    """Clustered about the gateway-target midpoint; taller towards the core."""
    centre = (0.5 * _SIDE + rng.uniform(-1.5, 1.5), 0.5 * _SIDE + rng.uniform(-1.5, 1.5))
    count = n or int(rng.integers(24, 33))
    rects, _ = _scattered(rng, keep_clear, count, 28, (1.8, 4.0), 1.0, 0.0, centre, 0.2 * _SIDE)
    heights = []
    for x0, y0, x1, y1 in rects:
        r = np.hypot((x0 + x1) / 2 - centre[0], (y0 + y1) / 2 - centre[1])
        core = np.exp(-((r / (0.25 * _SIDE)) ** 2))
        heights.append(min(_HEIGHT + 2.0, rng.uniform(2.0, 4.0) + 5.0 * core + rng.uniform(0.0, 1.5)))
    buildings = _boxes(rects, heights)
    return [_maybe_l_shape(rng, b) for b in buildings]


def _grid(rng, keep_clear, _n):
    """Blocks and streets; a block holds one, two or four lots, or stays open."""
    street, block = rng.uniform(1.3, 1.8), rng.uniform(3.5, 4.5)
    pitch = street + block
    offset = rng.uniform(0.0, pitch, size=2)
    buildings = []
    for bx in np.arange(offset[0] - pitch, _SIDE, pitch):
        for by in np.arange(offset[1] - pitch, _SIDE, pitch):
            if rng.random() < 0.15:
                continue
            lots = _split_block((bx, by, bx + block, by + block), int(rng.choice([1, 2, 4])), rng)
            for lot in lots:
                if _fits(lot, [], 0.0, keep_clear):
                    h = _low(rng) if rng.random() < 0.25 else _tall(rng)
                    building = [((lot[0], lot[1], 0.0), (lot[2], lot[3], h))]
                    buildings.append(_maybe_l_shape(rng, building) if len(lots) == 1 else building)
    return buildings


def _split_block(rect, lots: int, rng):
    x0, y0, x1, y1 = rect
    setback = rng.uniform(0.2, 0.4)
    if lots == 1:
        return [(x0, y0, x1, y1)]
    xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
    if lots == 2:
        if rng.random() < 0.5:
            return [(x0, y0, xm - setback, y1), (xm + setback, y0, x1, y1)]
        return [(x0, y0, x1, ym - setback), (x0, ym + setback, x1, y1)]
    return [(x0, y0, xm - setback, ym - setback), (xm + setback, y0, x1, ym - setback),
            (x0, ym + setback, xm - setback, y1), (xm + setback, ym + setback, x1, y1)]


def _maybe_l_shape(rng, building):
    """With probability 0.15, cut a corner off a box building: an L of two boxes (non-convex)."""
    (lo, hi), = building
    if rng.random() >= 0.15:
        return building
    x0, y0, _ = lo
    x1, y1, h = hi
    xc, yc = x0 + rng.uniform(0.45, 0.65) * (x1 - x0), y0 + rng.uniform(0.45, 0.65) * (y1 - y0)
    return [((x0, y0, 0.0), (xc, y1, h)), ((xc, y0, 0.0), (x1, yc, h))]


@dataclass(frozen=True)
class _CanyonSettings:
    """Base-metre settings of the canyon family (see the module docstring for how chosen)."""

    walls: int                           # walls across the gateway-target line
    offset: tuple[float, float]          # |y| of a wall's gap centre off the line, m
    gap: tuple[float, float]             # width of the gap, m
    thickness: tuple[float, float]       # wall depth along x, m
    segment: tuple[float, float]         # length of one wall building along y, m
    clutter: int                         # low buildings scattered between the walls


_CANYON = _CanyonSettings(walls=2, offset=(3.0, 4.0), gap=(1.8, 2.4), thickness=(1.5, 2.5), segment=(3.0, 6.0),
                          clutter=6)


def _canyon(rng, keep_clear, _n):
    """Walls of tall buildings across the line, each with one street gap set off the line,
    alternately to either side; a few low buildings between them (which a chain may overfly)."""
    cfg = _CANYON
    (gx, gy), (tx, ty) = keep_clear
    xs = gx + (tx - gx) * (np.arange(cfg.walls) + 1) / (cfg.walls + 1)
    side = 1.0 if rng.random() < 0.5 else -1.0
    buildings, rects = [], []
    for i, xc in enumerate(xs):
        depth = rng.uniform(*cfg.thickness)
        x0, x1 = xc - depth / 2, xc + depth / 2
        y_line = gy + (ty - gy) * (xc - gx) / (tx - gx)
        centre = y_line + side * (-1.0) ** i * rng.uniform(*cfg.offset)
        width = rng.uniform(*cfg.gap)
        for lo, hi in ((0.0, centre - width / 2), (centre + width / 2, _SIDE)):
            y = lo
            while y < hi - 1e-9:     # wall buildings abut: the gap is the only way through
                y_end = min(hi, y + rng.uniform(*cfg.segment))
                if hi - y_end < cfg.segment[0] / 2:
                    y_end = hi      # no sliver at the end
                buildings.append([((x0, y, 0.0), (x1, y_end, _tall(rng)))])
                rects.append((x0, y, x1, y_end))
                y = y_end
    placed = list(rects)
    for _ in range(60 * cfg.clutter):
        if len(placed) - len(rects) == cfg.clutter:
            break
        w, d = rng.uniform(1.5, 3.0, size=2)
        cx, cy = rng.uniform(gx + _CLEAR, tx - _CLEAR), rng.uniform(0.0, _SIDE)
        rect = (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)
        if _fits(rect, placed, 0.9, keep_clear):
            placed.append(rect)
            buildings.append([((rect[0], rect[1], 0.0), (rect[2], rect[3], _low(rng)))])
    return buildings
