"""What path planners share: the free-space grid and its routes, path-to-chain resampling,
line-of-sight hop spreading, and the planar twin of a scenario for the 2D planners.
"""

from ._planar import PlanarMap, planar_twin
from ._routes import (
    FreeGrid,
    PlannerValidity,
    grid_route_chain,
    line_of_sight_hops,
    path_to_chain,
    resample_path,
    spread_hops,
)

__all__ = [
    "PlanarMap",
    "planar_twin",
    "FreeGrid",
    "PlannerValidity",
    "grid_route_chain",
    "line_of_sight_hops",
    "path_to_chain",
    "resample_path",
    "spread_hops",
]
