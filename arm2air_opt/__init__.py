"""arm2air_opt: relay UAV chains in 3D cities as an optimisation library: scenarios, cities,
channel model, exact verification, free-space corridors, the mixed-integer corridor model
(SCIP, HiGHS, Drake), the CasADi/IPOPT refinement NLP and ``solve()``. Imports numpy and
scipy at import time; casadi, pydrake, pyscipopt, highspy (and matplotlib) when used. Never
torch.

    import arm2air_opt as ao
    scn = ao.generate_city("downtown", seed=7)
    m = ao.evaluate(scn, ao.straight_chain(scn))
    res = ao.solve(scn, method="arm2air", time_limit=30)
"""

from ._channel import MAX_PATHLOSS_EXPONENT, MIN_MODEL_DISTANCE_M, ChannelModel, fresnel_radius_m
from ._cities import FAMILIES, SCALE_LIMITS, SPLITS, TARGET_SCALE, generate_city, split_scenarios, split_specs
from ._cityjson import CityJSONWarning, import_cityjson, shipped_city
from ._coarse import coarse_chain
from ._assignment_bound import AssignmentBound, assignment_bound
from ._conic_mip import ConicMIP, to_conic_mip
from ._corridor_model import (CorridorProblem, build_corridor_problem, geometric_order, hop_assignment,
                             infer_assignment, nearest_assignment, repair_violation_m)
from ._corridors import (COVERAGE_SAMPLES, COVERAGE_SEED, SOLVER_PAD_M, Corridors, corridors_from_boxes,
                         corridors_from_halfspaces, coverage_sample, free_space_corridors)
from ._errors import ChainError, InputError, ScenarioError
from ._geometry import LOS_TOL_M, Box, Building, ConvexPolytope, ObstacleSet, segments_blocked
from ._planar import PlanarMap, planar_twin
from ._planning import (FreeGrid, PlannerValidity, grid_route_chain, line_of_sight_hops, path_to_chain,
                        resample_path, spread_hops)
from ._plotting import plot_chains_grid, plot_scenario
from ._figures import METRIC_LABELS, plot_metric_boxes, plot_representative, plot_search_cost
from ._pointcloud import obstacle_point_cloud
from ._mi_backends import BACKENDS, EXACT_BACKENDS, CorridorSolution, solve_corridor_problem
from ._nlp import NLPSolution, NLPWeights, RefinementNLP, refinement_nlp
from ._context import Candidate, RefineOptions, SolveContext, better
from ._methods import METHOD_ENTRY_POINT_GROUP, MethodSpec, get_method, methods, register_method
from ._refine import proposal_order, solve
from ._warmstart import (COLD_LOAD_ALLOWANCE_S, ENTRY_POINT_GROUP, ChainStart, CoarseChainStart, Proposals,
                         StraightLineStart, WarmStart, default_warm_start, default_warm_start_loaded)
from ._detour_bound import detour_bound
from ._region_graph_bound import RegionGraphBound, RegionGraphChecks, region_graph_bound
from ._relaxation_bound import RelaxationBound, reach_pruned, relaxation_bound
from ._metrics import (LENGTH_TOL_M, RATE_RTOL, Metrics, MetricsBatch, as_chain, blocked_hops, evaluate, evaluate_many,
                       straight_chain, straight_line_bound)
from ._result import Result, Status
from ._scenario import CLEARANCE_PER_RANGE, MAX_BUILDINGS, MAX_LENGTH_M, MAX_RELAYS, Provenance, RangeWarning, Scenario, Workspace
from ._scenario_io import load_scenario, save_scenario, scenario_from_dict, scenario_to_dict, scenario_to_json
from ._view import ENDPOINT_TOL_M, view

__version__ = "0.1.0"

__all__ = [
    # scenario model and files
    "Box", "Building", "ChannelModel", "ConvexPolytope", "ObstacleSet", "Provenance", "Scenario",
    "Workspace", "load_scenario", "save_scenario", "scenario_from_dict", "scenario_to_dict",
    "scenario_to_json", "CLEARANCE_PER_RANGE", "MAX_BUILDINGS", "MAX_LENGTH_M", "MAX_RELAYS", "RangeWarning",
    # errors
    "ChainError", "InputError", "ScenarioError",
    # cities
    "FAMILIES", "SCALE_LIMITS", "SPLITS", "TARGET_SCALE", "generate_city", "split_scenarios", "split_specs",
    "PlanarMap", "planar_twin", "obstacle_point_cloud",
    "CityJSONWarning", "import_cityjson", "shipped_city",
    # figures
    "plot_chains_grid", "plot_scenario", "METRIC_LABELS", "plot_metric_boxes", "plot_representative",
    "plot_search_cost", "ENDPOINT_TOL_M", "view",
    # verification, chains and results
    "LENGTH_TOL_M", "LOS_TOL_M", "MAX_PATHLOSS_EXPONENT", "MIN_MODEL_DISTANCE_M", "fresnel_radius_m", "RATE_RTOL", "Metrics", "MetricsBatch",
    "Result", "Status", "as_chain", "blocked_hops", "coarse_chain", "evaluate", "evaluate_many", "segments_blocked",
    "straight_chain", "straight_line_bound", "detour_bound",
    # what path planners share
    "FreeGrid", "PlannerValidity", "grid_route_chain", "line_of_sight_hops", "path_to_chain", "resample_path", "spread_hops",
    # free-space corridors and the mixed-integer corridor model
    "COVERAGE_SAMPLES", "COVERAGE_SEED", "SOLVER_PAD_M", "Corridors", "corridors_from_boxes", "corridors_from_halfspaces",
    "coverage_sample", "free_space_corridors",
    "BACKENDS", "EXACT_BACKENDS", "ConicMIP", "CorridorProblem", "CorridorSolution", "build_corridor_problem",
    "infer_assignment", "nearest_assignment", "hop_assignment", "geometric_order", "repair_violation_m",
    "solve_corridor_problem", "to_conic_mip", "AssignmentBound", "assignment_bound", "RelaxationBound",
    "reach_pruned", "relaxation_bound", "RegionGraphBound", "RegionGraphChecks", "region_graph_bound",
    # refinement NLP, warm starts and solve()
    "NLPSolution", "NLPWeights", "RefineOptions", "RefinementNLP", "refinement_nlp", "proposal_order", "solve",
    # the method registry and the context every method works with
    "Candidate", "METHOD_ENTRY_POINT_GROUP", "MethodSpec", "SolveContext", "better", "get_method", "methods",
    "register_method",
    "ENTRY_POINT_GROUP", "ChainStart", "CoarseChainStart", "Proposals", "StraightLineStart", "WarmStart",
    "default_warm_start", "default_warm_start_loaded", "COLD_LOAD_ALLOWANCE_S",
]
