"""Obstacle point clouds sampled from building surfaces (the paper's 96 obstacle tokens)."""

from __future__ import annotations

import numpy as np

from .._validate import integer
from ._geometry import Box, boxes_triangles, part_triangles
from ._scenario import Scenario

__all__ = ["obstacle_point_cloud"]

_OVERSAMPLE = 16


def obstacle_point_cloud(scenario: Scenario, n_points: int = 96, *, rng: np.random.Generator,
                         spread: bool = True) -> np.ndarray:
    """(n_points, 3) points on the buildings' surfaces (bottom faces excluded).

    Points are drawn uniformly by area; with ``spread`` a cloud ``_OVERSAMPLE`` times larger
    is thinned by farthest-point sampling, so that small buildings are not missed.
    A map without buildings gives ``n_points`` copies of nothing: an empty (0, 3) array.
    """
    n_points = integer(n_points, "n_points", minimum=1)
    parts = [part for b in scenario.buildings for part in b.parts]
    if not parts:
        return np.zeros((0, 3))
    # Boxes (the common case) in one vectorised step; other parts one by one, in part order
    is_box = np.array([isinstance(p, Box) for p in parts])
    obs = scenario.obstacles
    tri_of = np.empty(len(parts), dtype=object)
    box_tris = boxes_triangles(obs.aabb_min[is_box], obs.aabb_max[is_box])
    for k, t in zip(np.flatnonzero(is_box), box_tris):
        tri_of[k] = t
    for k in np.flatnonzero(~is_box):
        tri_of[k] = part_triangles(parts[k])
    tri = np.concatenate(list(tri_of))
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(normal, axis=1)
    not_floor = normal[:, 2] / (2.0 * area) > -0.99  # floors face straight down; nothing sees them
    tri, area = tri[not_floor], area[not_floor]
    n_draw = n_points * _OVERSAMPLE if spread else n_points
    pick = rng.choice(len(tri), size=n_draw, p=area / area.sum())
    u, w = rng.random((2, n_draw))
    flip = u + w > 1.0
    u[flip], w[flip] = 1.0 - u[flip], 1.0 - w[flip]
    t = tri[pick]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0])
    return _farthest_points(pts, n_points, rng) if spread else pts


def _farthest_points(pts: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    # squared distances: the same argmax, a third less time than norms
    chosen = [int(rng.integers(len(pts)))]
    diff = pts - pts[chosen[0]]
    dist2 = np.einsum("ij,ij->i", diff, diff)
    for _ in range(k - 1):
        chosen.append(int(np.argmax(dist2)))
        diff = pts - pts[chosen[-1]]
        np.minimum(dist2, np.einsum("ij,ij->i", diff, diff), out=dist2)
    return pts[chosen]
