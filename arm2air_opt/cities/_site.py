"""The site layer: from buildings in metres to a relay Scenario, whatever the file format.

The city importers share it; only reading the format is theirs. A new importer must provide:

* its options checked with :func:`site_options` before it reads the file (so that bad options
  fail the same way for every format);
* each building as a name and its convex pieces, every piece an array (k, 3) of vertices in
  metres in the source CRS that spans a volume (:func:`spans_volume`; the importer drops the
  others and reports them in its own warning), and an error of its own when none is left;
* a call to :func:`site_scenario` with its family and source names for the Provenance.

Obstacles. Each piece becomes the *convex hull* of its vertices. The hull contains the
piece, so it is conservative for line of sight: every segment that the real building blocks
is blocked by the hull as well (a hull may block more: courtyards, L-shaped footprints and
the space under a gable become solid). A chain with line of sight among the hulls has it in
the real city.

Crop and frame. With ``crop = (xmin, ymin, xmax, ymax)`` (source coordinates) the buildings
whose horizontal bounding box meets it are kept and it becomes the workspace's horizontal
extent; without it the buildings' horizontal extent does. The points are shifted to a local
frame: the workspace's minimum horizontal corner becomes (0, 0) and the lowest building
vertex z = 0. The source point that became the local origin is recorded in
``Provenance(family=..., source=..., origin=...)``.

Altitude. Default corridor: ``z_min = 3`` m and ``z_max`` the 75th percentile of building
tops, at least ``z_min + 3``; the workspace reaches 5 m above the tallest building.

Endpoints, when not given, are chosen deterministically: along the workspace's longer
horizontal axis, on both sides of its centre, about ``min(0.8 L, 0.6 (N+1) r_max)`` apart
(so that N relays can bridge them), the gateway at ``z_min`` and the target mid-corridor.
Offsets along the axis (both points together) and sideways (each on its own) are searched on
a grid, least offset first, for a pair with both points clear of every building by
``d_safe`` and by the line-of-sight clearance; a pair whose straight segment is blocked is
preferred, so that the problem is not trivial. Given endpoints closer to a building than the
clearance (``CLEARANCE_PER_RANGE * r_max``, 0.25 m at 13.5 m) are refused, naming the endpoint,
the building and the clearance: no hop could leave them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import _validate as v
from .._errors import ScenarioError
from ..scene._channel import ChannelModel
from ..scene._geometry import Building, ConvexPolytope, ObstacleSet, segments_blocked
from ..scene._scenario import CLEARANCE_PER_RANGE, Provenance, Scenario, Workspace

__all__ = ["SiteOptions", "SourceBuilding", "meets", "site_options", "site_scenario", "spans_volume"]

_DEFAULT_Z_MIN_M = 3.0
_MIN_CORRIDOR_M = 3.0
_TOP_MARGIN_M = 5.0
_SEARCH_STEPS = 41  # grid values per axis of the endpoint search (odd: includes offset 0)
_PAIRS_PER_TEST = 4096  # endpoint pairs tested at once for a blocked straight line
_FAT_VOLUME = 1e-6  # a thousand times ConvexPolytope's floor: far from any rounding question
_WINDOWS = (3, 7, 15)  # offsets per axis of the endpoint search's first windows (then all 41)

SourceBuilding = tuple[str, list[np.ndarray]]  # (name, vertices (k, 3) of each convex piece), source metres


@dataclass(frozen=True, eq=False)
class SiteOptions:
    """The importer options that do not depend on the format, checked by :func:`site_options`."""

    relays: int
    r_max: float
    d_safe: float
    gateway: object  # as given (Scenario checks it against the buildings) or None: automatic
    target: object
    rect: np.ndarray | None  # the crop (xmin, ymin, xmax, ymax), source coordinates
    altitude: object  # as given; checked once the building tops are known


def site_options(
    *, gateway=None, target=None, crop=None, relays: int = 7, r_max: float = 13.5, d_safe: float = 1.5, altitude=None
) -> SiteOptions:
    """Check the format-independent options (as in ``import_cityjson``) before any file is read."""
    relays = v.integer(relays, "relays", minimum=1)
    r_max = v.positive(r_max, "r_max")
    d_safe = v.non_negative(d_safe, "d_safe")
    if (gateway is None) != (target is None):
        missing = "gateway" if gateway is None else "target"
        raise ScenarioError(missing, None, "give both gateway and target, or neither")
    return SiteOptions(relays, r_max, d_safe, gateway, target, _crop_rect(crop), altitude)


def spans_volume(piece: np.ndarray) -> bool:
    """Do the vertices (k, 3) span a volume, so that their hull is an obstacle?"""
    local = piece - piece.min(axis=0)  # shifted: the test must not depend on the CRS offset
    if len(local) >= 4 and _fat_tetrahedron(local):
        return True  # the hull holds a tetrahedron far above ConvexPolytope's volume floor
    try:
        ConvexPolytope(local)
    except ScenarioError:
        return False
    return True


def _fat_tetrahedron(pts: np.ndarray) -> bool:
    """Four of the points span a tetrahedron of volume above ``_FAT_VOLUME`` x extent^3: then
    the hull is no thinner (ConvexPolytope refuses below 1e-9), without a qhull of its own; the
    site builds the hull once, in the local frame. Greedy: farthest point from a corner, from
    their line, from their plane."""
    a = pts[np.argmin(pts[:, 0])]
    b = pts[np.argmax(np.einsum("ij,ij->i", pts - a, pts - a))]
    ab = b - a
    cross = np.cross(pts - a, ab)
    c = pts[np.argmax(np.einsum("ij,ij->i", cross, cross))]
    normal = np.cross(ab, c - a)
    volume = float(np.max(np.abs((pts - a) @ normal))) / 6.0
    extent = float(np.max(np.ptp(pts, axis=0)))
    return volume > _FAT_VOLUME * extent ** 3


def site_scenario(buildings: list[SourceBuilding], options: SiteOptions, *, family: str, source: str) -> Scenario:
    """The Scenario of ``buildings`` (see the module docstring): crop, local frame, hulls,
    altitude corridor, endpoints, provenance ``(family, source, origin)``."""
    if not buildings:
        raise ScenarioError("buildings", source, "none to place in a scenario")
    rect = options.rect
    if rect is not None:
        buildings = [(name, pieces) for name, pieces in buildings if meets(pieces, rect)]
        if not buildings:
            raise ScenarioError("crop", rect.tolist(), "keeps no building")

    pts = np.vstack([p for _, pieces in buildings for p in pieces])
    lo_xy = rect[:2] if rect is not None else pts[:, :2].min(axis=0)
    hi_xy = rect[2:] if rect is not None else pts[:, :2].max(axis=0)
    origin = np.array([lo_xy[0], lo_xy[1], pts[:, 2].min()])
    # Hulls of the shifted points: qhull is far better conditioned near the origin than at CRS offsets.
    local = tuple(Building(tuple(ConvexPolytope(p - origin) for p in pieces), name=name) for name, pieces in buildings)
    tops = np.array([b.height for b in local])
    z_min, z_max = _altitude(options.altitude, tops)
    workspace = Workspace(
        min=np.zeros(3),
        max=[hi_xy[0] - lo_xy[0], hi_xy[1] - lo_xy[1], max(tops.max(), z_max) + _TOP_MARGIN_M],
        z_min=z_min,
        z_max=z_max,
    )
    gateway, target = options.gateway, options.target
    if gateway is None:
        obstacles = ObstacleSet.from_buildings(local)
        keep = max(options.d_safe, CLEARANCE_PER_RANGE * options.r_max)  # the clearance Scenario will require
        gateway, target = _choose_endpoints(workspace, obstacles, options.relays, options.r_max, keep)
    return Scenario(
        gateway=gateway,
        target=target,
        buildings=local,
        workspace=workspace,
        relays=options.relays,
        r_max=options.r_max,
        d_safe=options.d_safe,
        channel=ChannelModel.paper(r_max_m=options.r_max),
        provenance=Provenance(family=family, source=source, origin=tuple(origin.tolist()), scale_h=1.0, scale_v=1.0),
    )


# --- options --------------------------------------------------------------------------------


def _crop_rect(crop) -> np.ndarray | None:
    if crop is None:
        return None
    rect = v.array(crop, "crop", (4,))
    if rect[0] >= rect[2] or rect[1] >= rect[3]:
        raise ScenarioError("crop", rect.tolist(), "needs xmin < xmax and ymin < ymax")
    return rect


def meets(pieces: list[np.ndarray], rect: np.ndarray) -> bool:
    """Does the horizontal bounding box of the building meet the rectangle (closed)?"""
    pts = np.vstack(pieces)
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    return bool(np.all(lo <= rect[2:]) and np.all(hi >= rect[:2]))


def _altitude(altitude, tops: np.ndarray) -> tuple[float, float]:
    if altitude is not None:
        z_min, z_max = v.array(altitude, "altitude", (2,))
        return float(z_min), float(z_max)
    z_min = _DEFAULT_Z_MIN_M
    return z_min, max(float(np.percentile(tops, 75)), z_min + _MIN_CORRIDOR_M)


# --- endpoints --------------------------------------------------------------------------------


def _choose_endpoints(ws: Workspace, obstacles: ObstacleSet, relays: int, r_max: float, keep_m: float,
                      windows: tuple[int, ...] = _WINDOWS):
    """A deterministic (gateway, target) pair at least ``keep_m`` from every building;
    blocked if possible.

    Both points move together along the longer axis ``u`` (offset ``du``) and each on its own
    across it (``dw_g``, ``dw_t``, at most half the separation apart); pairs with the least
    total offset come first (ties in grid order). The grid is searched in growing windows of
    the ``k`` offsets nearest 0 per axis (``windows``, then the whole grid): a blocked pair of
    total offset below every offset left out of the window is the whole grid's first, so the
    answer is the same as one search of the grid, at the cost of the points near the centre
    (the clearance test costs points x building parts: most of a big city's import).
    """
    size = ws.size[:2]
    u = int(np.argmax(size))
    w = 1 - u
    sep = min(0.8 * size[u], 0.6 * (relays + 1) * r_max)
    reach_u = (size[u] - sep) / 2 - min(keep_m, 0.05 * size[u])
    reach_w = size[w] / 2 - min(keep_m, 0.25 * size[w])
    du = np.linspace(-reach_u, reach_u, _SEARCH_STEPS)
    dw = np.linspace(-reach_w, reach_w, _SEARCH_STEPS)
    near_u, near_w = np.argsort(np.abs(du), kind="stable"), np.argsort(np.abs(dw), kind="stable")

    def grid(iu: np.ndarray, iw: np.ndarray, shift_u: float, z: float) -> np.ndarray:  # (len iu, len iw, 3)
        pts = np.empty((len(iu), len(iw), 3))
        pts[..., u] = (ws.min[u] + ws.max[u]) / 2 + shift_u + du[iu][:, None]
        pts[..., w] = (ws.min[w] + ws.max[w]) / 2 + dw[iw][None, :]
        pts[..., 2] = z
        return pts

    best = None
    for k in [*(k for k in windows if k < _SEARCH_STEPS), _SEARCH_STEPS]:
        iu, iw = np.sort(near_u[:k]), np.sort(near_w[:k])  # grid order inside the window
        left_out = min(np.abs(du[near_u[k]]) if k < len(du) else np.inf,
                       np.abs(dw[near_w[k]]) if k < len(dw) else np.inf)
        g = grid(iu, iw, -sep / 2, ws.z_min)
        t = grid(iu, iw, sep / 2, (ws.z_min + ws.z_max) / 2)
        g_ok = (obstacles.building_containing(g.reshape(-1, 3), grow=keep_m) < 0).reshape(g.shape[:2])
        t_ok = (obstacles.building_containing(t.reshape(-1, 3), grow=keep_m) < 0).reshape(t.shape[:2])
        ok = g_ok[:, :, None] & t_ok[:, None, :] & (np.abs(dw[iw][:, None] - dw[iw][None, :]) <= sep / 2)[None]
        i_u, i_g, i_t = np.nonzero(ok)
        if len(i_u) == 0:
            continue
        cost = du[iu][i_u] ** 2 + dw[iw][i_g] ** 2 + dw[iw][i_t] ** 2
        order = np.argsort(cost, kind="stable")
        starts, ends = g[i_u[order], i_g[order]], t[i_u[order], i_t[order]]
        best = (starts[0], ends[0])
        # only pairs that no pair outside the window can precede (ties included: strictly below)
        sure = int(np.searchsorted(cost[order], left_out ** 2, side="left"))
        for lo in range(0, sure, _PAIRS_PER_TEST):  # the first blocked pair, if any
            chunk = slice(lo, min(lo + _PAIRS_PER_TEST, sure))
            blocked, _ = segments_blocked(starts[chunk], ends[chunk], obstacles)
            if len(blocked):
                return starts[lo + blocked.min()], ends[lo + blocked.min()]
    if best is None:
        raise ScenarioError(
            "gateway", None, "found no gateway/target pair clear of the buildings; give them explicitly"
        )
    return best
