"""Lower bounds on the optimum's longest hop, each naming the model it holds for: the
assignment bound (one fixed assignment), the detour bound (every verified chain), the
region-graph bound and the convex relaxation (the corridor model's chains). The straight-line
bound lives with the verifier (``scene``).
"""

from ._assignment import AssignmentBound, assignment_bound
from ._detour import detour_bound
from ._region_graph import RegionGraphBound, RegionGraphChecks, region_graph_bound
from ._relaxation import RelaxationBound, reach_pruned, relaxation_bound

__all__ = [
    "AssignmentBound",
    "assignment_bound",
    "detour_bound",
    "RegionGraphBound",
    "RegionGraphChecks",
    "region_graph_bound",
    "RelaxationBound",
    "reach_pruned",
    "relaxation_bound",
]
