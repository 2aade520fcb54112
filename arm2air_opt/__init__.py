"""arm2air_opt: scenarios, cities, channel model and exact verification of relay UAV chains
in 3D cities. Imports numpy and scipy (and matplotlib, lazily, for figures) only.

    import arm2air_opt as ao
    scn = ao.generate_city("downtown", seed=7)
    m = ao.evaluate(scn, ao.straight_chain(scn))
"""

from ._channel import MIN_MODEL_DISTANCE_M, ChannelModel
from ._cities import FAMILIES, SPLITS, TARGET_SCALE, generate_city, split_scenarios, split_specs
from ._cityjson import CityJSONWarning, import_cityjson, shipped_city
from ._coarse import coarse_chain
from ._errors import ChainError, InputError, ScenarioError
from ._geometry import LOS_TOL_M, Box, Building, ConvexPolytope, ObstacleSet, segments_blocked
from ._planar import PlanarMap, planar_twin
from ._plotting import plot_chains_grid, plot_scenario
from ._pointcloud import obstacle_point_cloud
from ._metrics import LENGTH_TOL_M, RATE_RTOL, Metrics, MetricsBatch, as_chain, evaluate, evaluate_many, straight_chain
from ._result import Result, Status
from ._scenario import Provenance, Scenario, Workspace
from ._scenario_io import load_scenario, save_scenario, scenario_from_dict, scenario_to_dict, scenario_to_json

__version__ = "0.1.0"

__all__ = [
    # scenario model and files
    "Box", "Building", "ChannelModel", "ConvexPolytope", "ObstacleSet", "Provenance", "Scenario",
    "Workspace", "load_scenario", "save_scenario", "scenario_from_dict", "scenario_to_dict",
    "scenario_to_json",
    # errors
    "ChainError", "InputError", "ScenarioError",
    # cities
    "FAMILIES", "SPLITS", "TARGET_SCALE", "generate_city", "split_scenarios", "split_specs",
    "PlanarMap", "planar_twin", "obstacle_point_cloud",
    "CityJSONWarning", "import_cityjson", "shipped_city",
    # figures
    "plot_chains_grid", "plot_scenario",
    # verification, chains and results
    "LENGTH_TOL_M", "LOS_TOL_M", "MIN_MODEL_DISTANCE_M", "RATE_RTOL", "Metrics", "MetricsBatch",
    "Result", "Status", "as_chain", "coarse_chain", "evaluate", "evaluate_many", "segments_blocked",
    "straight_chain",
]
