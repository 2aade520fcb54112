"""The mixed-integer corridor model: every hop in one free region (``CorridorProblem``), its
conic MIP form (``ConicMIP``), the backends that solve it (``backends``), and the child-process
isolation that turns a native crash or hang into a status.
"""

from ._conic_mip import ConicMIP, to_conic_mip
from ._corridor_model import (
    CorridorProblem,
    build_corridor_problem,
    geometric_order,
    hop_assignment,
    infer_assignment,
    nearest_assignment,
    repair_violation_m,
)
from .backends import BACKENDS, EXACT_BACKENDS, CorridorSolution, solve_corridor_problem

__all__ = [
    "ConicMIP",
    "to_conic_mip",
    "CorridorProblem",
    "build_corridor_problem",
    "infer_assignment",
    "nearest_assignment",
    "hop_assignment",
    "geometric_order",
    "repair_violation_m",
    "BACKENDS",
    "EXACT_BACKENDS",
    "CorridorSolution",
    "solve_corridor_problem",
]
