"""Free space as convex regions: the exact free-box decomposition, Iris polytopes, the
region maths they share (containment, overlap, coverage) and a small LP helper.
"""

from ._corridors import (
    COVERAGE_SAMPLES,
    COVERAGE_SEED,
    SOLVER_PAD_M,
    Corridors,
    corridors_from_boxes,
    corridors_from_halfspaces,
    coverage_sample,
    free_space_corridors,
)

__all__ = [
    "COVERAGE_SAMPLES",
    "COVERAGE_SEED",
    "SOLVER_PAD_M",
    "Corridors",
    "corridors_from_boxes",
    "corridors_from_halfspaces",
    "coverage_sample",
    "free_space_corridors",
]
