"""What a track builds once and every step reuses: the free-space corridors of the space that
any of its steps can reach (the steps' targets differ, the buildings do not)."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from ..corridors._boxes import _inflated_boxes
from ..corridors._corridors import (
    _EXACT,
    SOLVER_PAD_M,
    Corridors,
    _boxes_corridors,
    coverage_sample,
    free_space_corridors,
)
from ..corridors._regions import _domain
from ..corridors._tiles import box_decomposition
from ..scene._geometry import Box
from ..scene._scenario import Scenario

__all__ = ["track_corridors"]


def track_corridors(scenarios: Sequence[Scenario], method: str = "auto") -> Corridors | None:
    """One box decomposition (one exact grid, or tiles where that is too large) of the union of
    the steps' reachable boxes (each step's ``free_space_corridors`` domain), valid for every
    step since the buildings are the same;
    None where the map needs IRIS (its regions are seeded at the endpoints, so each step builds
    its own). Every step's corridor problem is then built from these regions."""
    first = scenarios[0]
    all_boxes = all(isinstance(p, Box) for bld in first.buildings for p in bld.parts)
    if method == "iris" or not all_boxes:
        return None
    if len(scenarios) == 1:
        return free_space_corridors(first, method="boxes")
    t0 = time.perf_counter()
    domains = np.array([_domain(s) for s in scenarios])            # (T, 2, 3)
    d_lo, d_hi = domains[:, 0].min(axis=0), domains[:, 1].max(axis=0)
    margin = first.clearance_m + SOLVER_PAD_M
    lo, hi, decomposition = box_decomposition(d_lo, d_hi, *_inflated_boxes(first, margin, d_lo, d_hi))
    # the tiled boxes' coverage is measured (on the first step's sample: its domain lies in the union)
    sample = _EXACT if decomposition == "grid" else coverage_sample(first, margin)
    return _boxes_corridors(lo, hi, margin, sample, t0, decomposition)
