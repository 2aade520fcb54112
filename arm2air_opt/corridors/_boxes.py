"""Box cities: the exact decomposition of the free space into maximal free boxes.

The grid is coordinate-compressed from the domain bounds and the inflated boxes' faces, so
each cell is wholly free or wholly occupied; every free cell is covered by maximal free
boxes grown from seed cells (x-first and y-first, for long streets along either axis).
"""

from __future__ import annotations

import numpy as np

from .._errors import InputError
from ..scene._scenario import Scenario
from ._regions import _check_deadline, _near_parts

__all__: list[str] = []

_MERGE_M = 1e-9             # m: grid coordinates closer than this are one coordinate
# Cells of the coordinate-compressed box grid (bool grid + int64 prefix sums: ~9 bytes each)
_MAX_GRID_CELLS = 40_000_000
# Cells scanned at a time for the next uncovered seed (the first in flat order, as a scan of
# the whole grid would find, without rescanning the covered prefix for every seed)
_SEED_SCAN = 4096
_ORDERS = ((0, 1, 2), (1, 0, 2))  # growth orders of each seed's boxes: long streets along x and along y


def _inflated_boxes(scn: Scenario, margin: float, d_lo, d_hi) -> tuple[np.ndarray, np.ndarray]:
    """(K, 3) lower and upper corners of every Box part grown by ``margin`` that meets the
    domain (a Box part's bounding box is the part)."""
    near = _near_parts(scn, margin, d_lo, d_hi)
    obs = scn.obstacles
    return obs.aabb_min[near] - margin, obs.aabb_max[near] + margin


def _axis_coords(lo: float, hi: float, faces: np.ndarray) -> np.ndarray:
    """Sorted grid coordinates on one axis: the domain ends and every face inside them."""
    c = np.unique(np.concatenate([[lo, hi], np.clip(faces, lo, hi)]))
    c = c[np.concatenate([[True], np.diff(c) > _MERGE_M])]  # near-equal faces make no slivers
    c[-1] = hi
    return c


def _grown_boxes(d_lo, d_hi, p_lo, p_hi, deadline: float | None = None) -> tuple[list, list, list]:
    """The grid coordinates per axis, every box grown from a seed cell as grid indices
    [lo0, lo1, lo2, hi0, hi1, hi2] (with repeats and boxes inside others), and the index into
    ``_ORDERS`` of the growth order of each."""
    coords = [_axis_coords(d_lo[k], d_hi[k], np.concatenate([p_lo[:, k], p_hi[:, k]])) for k in range(3)]
    centres = [0.5 * (c[:-1] + c[1:]) for c in coords]
    shape = tuple(len(c) for c in centres)
    cells = int(np.prod(shape, dtype=np.int64))
    if cells > _MAX_GRID_CELLS:
        raise InputError("buildings", f"{len(p_lo)} parts within reach",
                         f"the exact box decomposition needs {cells:,} grid cells, more than "
                         f"{_MAX_GRID_CELLS:,}; use method='iris' or a smaller map")
    occ = np.zeros(shape, dtype=bool)
    for lo, hi in zip(p_lo, p_hi):  # faces lie on grid lines: a cell is in iff its centre is
        (x0, x1), (y0, y1), (z0, z1) = (np.searchsorted(centres[k], [lo[k], hi[k]]) for k in range(3))
        occ[x0:x1, y0:y1, z0:z1] = True
    # prefix[i, j, k] = occupied cells in [0, i) x [0, j) x [0, k): any slab count in O(1)
    prefix = np.zeros(tuple(n + 1 for n in shape), dtype=np.int64)
    prefix[1:, 1:, 1:] = occ.cumsum(0).cumsum(1).cumsum(2)
    along = [np.moveaxis(prefix, k, 0) for k in range(3)]  # axis k first, the others in order

    def grow(cell, order):
        lo, hi = list(cell), [c + 1 for c in cell]
        for k in order:  # growing an axis fully before the next leaves a box no face of which can move
            j, m = [x for x in range(3) if x != k]
            pk = along[k]
            # occupied cells of the box's cross-section in the layers before each index:
            # non-decreasing, and flat exactly over the free layers next to the box
            slab = pk[:, hi[j], hi[m]] - pk[:, lo[j], hi[m]] - pk[:, hi[j], lo[m]] + pk[:, lo[j], lo[m]]
            hi[k] = int(slab.searchsorted(slab[hi[k]], side="right")) - 1
            lo[k] = int(slab.searchsorted(slab[lo[k]], side="left"))
        return lo + hi

    covered = occ.copy(order="C")
    flat = covered.reshape(-1)        # a view (C order): covering a box shows here
    found, grown_by = [], []
    cursor = 0                        # every cell before it is covered, and stays so
    while True:
        _check_deadline(deadline, "the box decomposition")
        free = np.flatnonzero(~flat[cursor:cursor + _SEED_SCAN])
        while len(free) == 0 and cursor + _SEED_SCAN < flat.size:
            cursor += _SEED_SCAN
            free = np.flatnonzero(~flat[cursor:cursor + _SEED_SCAN])
        if len(free) == 0:
            break
        cursor += int(free[0])
        cell = np.unravel_index(cursor, shape)
        for n, order in enumerate(_ORDERS):
            box = grow(cell, order)
            found.append(box)
            grown_by.append(n)
            covered[box[0] : box[3], box[1] : box[4], box[2] : box[5]] = True
    return coords, found, grown_by


def _free_boxes(d_lo, d_hi, p_lo, p_hi, deadline: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Maximal free boxes (R, 3) lo, hi covering every free cell, largest volume first."""
    coords, found, _ = _grown_boxes(d_lo, d_hi, p_lo, p_hi, deadline)
    if not found:
        return np.zeros((0, 3)), np.zeros((0, 3))
    boxes = np.unique(np.array(found, dtype=np.int64), axis=0)
    lo_i, hi_i = boxes[:, :3], boxes[:, 3:]
    inside = np.all((lo_i[None] <= lo_i[:, None]) & (hi_i[:, None] <= hi_i[None]), axis=2)
    np.fill_diagonal(inside, False)
    keep = ~inside.any(axis=1)  # unique rows: no two boxes contain each other
    lo_i, hi_i = lo_i[keep], hi_i[keep]
    lo = np.column_stack([coords[k][lo_i[:, k]] for k in range(3)])
    hi = np.column_stack([coords[k][hi_i[:, k]] for k in range(3)])
    order = np.argsort(-np.prod(hi - lo, axis=1), kind="stable")
    return lo[order], hi[order]
