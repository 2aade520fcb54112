"""The 2D twin of a 3D map: the same footprints, every building an obstacle at any height.

The search-burden benchmark pairs each 3D map with this twin (identical horizontal
geometry), so that 2D and 3D planners face the same layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene._geometry import part_footprint
from ..scene._scenario import Scenario

__all__ = ["PlanarMap", "planar_twin"]


@dataclass(frozen=True, eq=False)
class PlanarMap:
    """Convex footprints (each (V, 2), counter-clockwise) in the workspace's xy rectangle.

    ``building_of_footprint`` maps footprints to building indices of the 3D scenario.
    """

    footprints: tuple[np.ndarray, ...]
    building_of_footprint: np.ndarray
    bounds_min: np.ndarray
    bounds_max: np.ndarray
    gateway: np.ndarray
    target: np.ndarray

    def contains(self, points) -> np.ndarray:
        """(M,) bool: which of the (M, 2) points lie strictly inside some footprint."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        inside = np.zeros(len(pts), dtype=bool)
        for poly in self.footprints:
            edge = np.roll(poly, -1, axis=0) - poly
            rel = pts[:, None, :] - poly[None]
            cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]
            inside |= np.all(cross > 0, axis=1)
        return inside


def planar_twin(scenario: Scenario) -> PlanarMap:
    footprints, owners = [], []
    for i, bld in enumerate(scenario.buildings):
        for part in bld.parts:
            footprints.append(part_footprint(part))
            owners.append(i)
    ws = scenario.workspace
    return PlanarMap(
        footprints=tuple(footprints),
        building_of_footprint=np.array(owners, dtype=np.int64),
        bounds_min=ws.min[:2].copy(),
        bounds_max=ws.max[:2].copy(),
        gateway=scenario.gateway[:2].copy(),
        target=scenario.target[:2].copy(),
    )
