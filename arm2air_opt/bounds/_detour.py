"""A certified lower bound on the longest hop that sees the buildings in the way.

The straight-line bound |t - g| / (N+1) ignores the city, so on every map whose straight line
is blocked it stays several per cent below the optimum and no chain can meet a gate built on
it. This bound follows the detour instead, and holds for every chain the verifier accepts:

- A verified chain is a path from g to t of N+1 straight hops that never passes through a
  building part grown by the clearance (the verifier's open set ``P' = {A x < b + c - tol}``).
  Every point of it lies in the slab ``zlo <= z <= zhi`` (the relays' altitude corridor, widened
  to hold the endpoints: a hop is a segment between two points of the slab).
- P' is convex, so wherever a vertical line meets P' at both ``zlo`` and ``zhi`` it meets P' at
  every altitude between: over the planar set ``S = {p : (p, zlo) in P' and (p, zhi) in P'}``
  the chain cannot pass at all. The chain's horizontal projection is a planar path from g to t
  that avoids every such S (a building too tall to overfly), so its length is at least the
  planar geodesic G among them, computed exactly on their visibility graph.
- Each hop has a horizontal and a vertical part, so the chain is at least
  ``sqrt(G^2 + (t_z - g_z)^2)`` long (Minkowski's inequality), and its longest hop at least that
  over N+1.

Buildings low enough to overfly do not count, and neither does the workspace boundary: both
only lower the bound, which stays valid. Only paths no longer than a reference chain matter
(the ellipse with foci g and t that holds every such path); obstacles outside it are skipped,
and so are all but the 60 nearest the gateway-target line in a large city, which again can
only lower the bound.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from ..scene._geometry import LOS_TOL_M
from ..scene._metrics import LENGTH_TOL_M
from ..scene._scenario import Scenario

__all__ = ["detour_bound"]

# Planar visibility: a sight line counts as blocked only where it crosses an obstacle deeper
# than this (metres); a doubtful sight line is kept, which can only shorten the geodesic.
_SIGHT_TOL_M = 1e-6
# At most this many walls (the nearest the gateway-target line): the visibility graph grows
# with their square; leaving walls out only lowers the bound, which stays valid.
_MAX_WALLS = 60


def detour_bound(scenario: Scenario, reference_longest_hop_m: float) -> float:
    """A lower bound (metres) on the longest hop of every verified chain of ``scenario`` whose
    longest hop is at most ``reference_longest_hop_m`` (that of a chain at hand): at least the
    straight-line bound, and larger wherever buildings too tall to overfly stand in the way.
    Valid for the optimum whenever the reference is a feasible chain's longest hop."""
    g, t = scenario.gateway, scenario.target
    hops = scenario.n_hops
    straight = float(np.linalg.norm(t - g)) / hops
    reach = hops * float(reference_longest_hop_m)          # no such chain is longer than this
    polygons = _walls(scenario, reach)
    if not polygons:
        return straight
    planar = _planar_geodesic(g[:2], t[:2], polygons)
    bound = float(np.hypot(planar, t[2] - g[2])) / hops
    return float(min(max(bound, straight), reference_longest_hop_m))


def _walls(scenario: Scenario, reach: float) -> list[np.ndarray]:
    """The planar sets S (counter-clockwise vertex arrays) of the parts too tall to overfly
    that reach into the ellipse {p : |p - g| + |p - t| <= reach}."""
    obs = scenario.obstacles
    if obs.n_parts == 0:
        return []
    g, t = scenario.gateway, scenario.target
    ws = scenario.workspace
    # the verifier lets relays sit LENGTH_TOL_M outside the altitude corridor
    zlo = min(ws.z_min - LENGTH_TOL_M, g[2], t[2])
    zhi = max(ws.z_max + LENGTH_TOL_M, g[2], t[2])
    grow = scenario.clearance_m - LOS_TOL_M
    # A part can span the slab only if its grown bounding box does; and it matters only if its
    # box meets the ellipse's bounding box (centre (g+t)/2, semi-axes reach/2 at most).
    centre = 0.5 * (g[:2] + t[:2])
    half = 0.5 * reach
    tall = (obs.aabb_min[:, 2] - grow < zlo) & (obs.aabb_max[:, 2] + grow > zhi)
    near = np.all((obs.aabb_max[:, :2] + grow > centre - half) & (obs.aabb_min[:, :2] - grow < centre + half), axis=1)
    candidates = np.flatnonzero(tall & near)
    # Nearest the gateway-target line first (the ellipse level of the box centre, less its
    # diagonal), so that a large city keeps the walls that matter within _MAX_WALLS.
    mid = 0.5 * (obs.aabb_min[candidates, :2] + obs.aabb_max[candidates, :2])
    size = np.linalg.norm(obs.aabb_max[candidates, :2] - obs.aabb_min[candidates, :2], axis=1) + 2 * grow
    level = np.linalg.norm(mid - g[:2], axis=1) + np.linalg.norm(mid - t[:2], axis=1) - size
    # A part whose faces are all axis-aligned is its bounding box: its slab set is the grown
    # footprint (tall enough, by the test above), without clipping face by face.
    axis_aligned = np.all(np.count_nonzero(obs.a[candidates], axis=2) <= 1, axis=1)
    out = []
    order = np.argsort(level, kind="stable")
    for k, boxed in zip(candidates[order], axis_aligned[order]):
        if len(out) == _MAX_WALLS:
            break
        if boxed:
            poly = _rectangle(obs.aabb_min[k, :2] - grow, obs.aabb_max[k, :2] + grow)
        else:
            poly = _slab_polygon(obs.a[k], obs.b[k] + grow, zlo, zhi, obs.aabb_min[k, :2] - grow - 1.0,
                                 obs.aabb_max[k, :2] + grow + 1.0)
        if poly is not None and _reaches_ellipse(poly, g[:2], t[:2], reach):
            out.append(poly)
    return out


def _slab_polygon(a: np.ndarray, b: np.ndarray, zlo: float, zhi: float, lo: np.ndarray,
                  hi: np.ndarray) -> np.ndarray | None:
    """{p : a (p, z) < b at z = zlo and z = zhi} as a convex polygon, or None if empty."""
    poly = _rectangle(lo, hi)
    normal = a[:, :2]
    for z in (zlo, zhi):
        rhs = b - a[:, 2] * z
        for n, d in zip(normal, rhs):
            if np.hypot(*n) < 1e-12:       # a roof, a floor or padding: holds everywhere or nowhere
                if d <= 0:
                    return None
                continue
            poly = _clip(poly, n, d)
            if poly is None:
                return None
    return poly


def _rectangle(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The axis-aligned rectangle [lo, hi] as a counter-clockwise vertex array."""
    return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])


def _clip(poly: np.ndarray, n: np.ndarray, d: float) -> np.ndarray | None:
    """The convex polygon ``poly`` cut to {p : n . p <= d} (Sutherland-Hodgman, one edge)."""
    side = poly @ n - d
    inside = side <= 0
    if inside.all():
        return poly
    if not inside.any():
        return None
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if inside[i]:
            out.append(poly[i])
        if inside[i] != inside[j]:
            s = side[i] / (side[i] - side[j])
            out.append(poly[i] + s * (poly[j] - poly[i]))
    return np.array(out) if len(out) >= 3 else None


def _reaches_ellipse(poly: np.ndarray, g: np.ndarray, t: np.ndarray, reach: float) -> bool:
    """Whether the polygon comes inside the ellipse: a vertex inside, or the segment g-t
    crossing it (an ellipse holds the segment between its foci)."""
    if np.any(np.linalg.norm(poly - g, axis=1) + np.linalg.norm(poly - t, axis=1) <= reach):
        return True
    return bool(_blocked(g[None], t[None], [poly])[0])


def _halfplanes(polygons: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Each polygon's edges as unit outward normals and offsets, padded with 0 . p <= 1."""
    faces = max(len(p) for p in polygons)
    normals = np.zeros((len(polygons), faces, 2))
    offsets = np.ones((len(polygons), faces))
    for k, poly in enumerate(polygons):
        edge = np.roll(poly, -1, axis=0) - poly
        n = np.stack([edge[:, 1], -edge[:, 0]], axis=1)        # outward for counter-clockwise order
        length = np.linalg.norm(n, axis=1)
        keep = length > 1e-12
        n = n[keep] / length[keep, None]
        normals[k, : len(n)] = n
        offsets[k, : len(n)] = np.einsum("ij,ij->i", n, poly[keep])
    return normals, offsets


def _blocked(p: np.ndarray, q: np.ndarray, polygons: list[np.ndarray], planes=None) -> np.ndarray:
    """(S,) whether each segment p -> q crosses some polygon's interior over a positive length
    (deeper than the sight tolerance): Cyrus-Beck clipping, batched over segments x polygons."""
    normals, offsets = planes if planes is not None else _halfplanes(polygons)
    d = q - p
    num = (offsets[None] - _SIGHT_TOL_M) - np.einsum("kfj,sj->skf", normals, p)
    den = np.einsum("kfj,sj->skf", normals, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = num / den
    s_lo = np.max(np.where(den < 0, ratio, 0.0), axis=2, initial=0.0)
    s_hi = np.min(np.where(den > 0, ratio, 1.0), axis=2, initial=1.0)
    outside = np.any((den == 0) & (num < 0), axis=2)
    return np.any((s_lo < s_hi) & ~outside, axis=1)


def _planar_geodesic(g: np.ndarray, t: np.ndarray, polygons: list[np.ndarray]) -> float:
    """Length of the shortest planar path from g to t around the polygons: Dijkstra on the
    visibility graph of g, t and the polygons' vertices (a shortest path bends only there)."""
    nodes = np.vstack([g, t] + polygons)
    planes = _halfplanes(polygons)
    i, j = np.triu_indices(len(nodes), k=1)
    free = np.ones(len(i), dtype=bool)
    step = max(1, 200_000 // max(len(polygons), 1))       # bounds the (pairs, polygons, faces) temporaries
    for lo in range(0, len(i), step):
        sl = slice(lo, lo + step)
        free[sl] = ~_blocked(nodes[i[sl]], nodes[j[sl]], polygons, planes)
    i, j = i[free], j[free]
    w = np.linalg.norm(nodes[i] - nodes[j], axis=1)
    graph = coo_matrix((w, (i, j)), shape=(len(nodes), len(nodes))).tocsr()
    dist = dijkstra(graph, directed=False, indices=0)
    return float(dist[1]) if np.isfinite(dist[1]) else float(np.linalg.norm(t - g))
