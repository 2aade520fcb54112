"""Free space as convex regions: the exact free-box decomposition, Iris polytopes, the
region maths they share (containment, overlap, coverage) and a small LP helper; and the free
polytopes grown around a chain's hops (``_hop_regions``, with the grown building parts of
``_grown_parts`` and the segment-to-box distance of ``_segment_box``).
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
