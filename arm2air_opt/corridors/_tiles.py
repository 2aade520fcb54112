"""Box cities too big for one grid: the free space as maximal free boxes, tile by tile.

The exact decomposition (``_boxes._free_boxes``) builds one coordinate-compressed grid of the
whole reach box; its size is the product of the distinct face coordinates on the three axes,
so it grows with the cube of the buildings (a 500-building downtown needs ~3e8 cells). Here
the reach box is split recursively (k-d style) until each tile's own compressed grid is small:
a tile only sees the faces of the parts that meet it, so the cost grows about linearly with
the buildings. Each cut is a face coordinate (it adds no grid line to either side), on the
axis and at the median face that leave the smaller larger child grid.

Inside each tile the exact maximal-box growth runs unchanged, so the tiles' boxes are free and
together cover every free cell of every tile: the free space of the reach box, exactly.
A tile's boxes are maximal only inside the tile, so a long street would end at every cut.
Rather than merging boxes that share a full face across a cut (which leaves a box that turns
a corner at a cut chopped), every box is then regrown against all the parts of the reach box,
axis by axis in the order it was grown, as the exact method grows its seeds: the regrown boxes
are maximal in the whole reach box, they only grow (coverage cannot fall), and the pieces of
one street grow into the same box, which deduplication then keeps once. Boxes contained in
another are dropped. The corridor model's adjacency counts touching faces, so boxes that meet
at a cut stay connected.

Coverage is not assumed: the caller measures it on the fixed coverage sample.
"""

from __future__ import annotations

import numpy as np

from . import _boxes
from ._boxes import _ORDERS, _axis_coords, _free_boxes, _grown_boxes
from ._regions import _check_deadline

__all__: list[str] = []

# Cells of a tile's compressed grid (also kept under _boxes._MAX_GRID_CELLS): small enough that
# a tile's grid is a few MB, big enough that few boxes end at a cut
_TILE_CELLS = 1_000_000
_TOL = 1e-9                 # m: faces this close count as touching, as the grid merges them (_MERGE_M)
_PAIRS = 4_000_000          # (box, part) pairs per vectorised chunk of the regrowth (~4 MB per mask)


def grid_cells(d_lo, d_hi, p_lo, p_hi) -> int:
    """Cells of the coordinate-compressed grid of the box [d_lo, d_hi] with parts (K, 3)."""
    faces = np.concatenate([p_lo, p_hi])
    return int(np.prod([len(_axis_coords(d_lo[k], d_hi[k], faces[:, k])) - 1 for k in range(3)], dtype=np.int64))


def box_decomposition(d_lo, d_hi, p_lo, p_hi, deadline: float | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """Maximal free boxes (R, 3) lo, hi in the domain, and which decomposition ran: ``"grid"``
    (the exact single grid, where it fits under ``_boxes._MAX_GRID_CELLS``) or ``"tiled"``."""
    if grid_cells(d_lo, d_hi, p_lo, p_hi) <= _boxes._MAX_GRID_CELLS:
        return (*_free_boxes(d_lo, d_hi, p_lo, p_hi, deadline), "grid")
    return (*tiled_free_boxes(d_lo, d_hi, p_lo, p_hi, deadline), "tiled")


def tiled_free_boxes(d_lo, d_hi, p_lo, p_hi, deadline: float | None = None,
                     tile_cells: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Maximal free boxes (R, 3) lo, hi covering every free point of the domain, largest
    volume first, built tile by tile (see the module docstring). ``tile_cells`` caps a tile's
    grid (default ``_TILE_CELLS``, and never above ``_boxes._MAX_GRID_CELLS``)."""
    d_lo, d_hi = np.asarray(d_lo, dtype=float), np.asarray(d_hi, dtype=float)
    p_lo, p_hi = np.asarray(p_lo, dtype=float).reshape(-1, 3), np.asarray(p_hi, dtype=float).reshape(-1, 3)
    cap = min(_TILE_CELLS if tile_cells is None else int(tile_cells), _boxes._MAX_GRID_CELLS)
    los, his, orders = [], [], []
    for t_lo, t_hi, idx in _tiles(d_lo, d_hi, p_lo, p_hi, max(cap, 1), deadline):
        coords, found, grown_by = _grown_boxes(t_lo, t_hi, p_lo[idx], p_hi[idx], deadline)
        if not found:
            continue
        rows = np.unique(np.column_stack([np.array(found, dtype=np.int64), grown_by]), axis=0)
        los.append(np.column_stack([coords[k][rows[:, k]] for k in range(3)]))
        his.append(np.column_stack([coords[k][rows[:, 3 + k]] for k in range(3)]))
        orders.append(rows[:, 6])
    if not los:
        return np.zeros((0, 3)), np.zeros((0, 3))
    lo, hi, order = np.concatenate(los), np.concatenate(his), np.concatenate(orders)
    for k, axes in enumerate(_ORDERS):
        _check_deadline(deadline, "the box decomposition")
        pick = order == k
        lo[pick], hi[pick] = _regrow(lo[pick], hi[pick], p_lo, p_hi, d_lo, d_hi, axes)
    return _maximal(lo, hi, deadline)


def _tiles(d_lo, d_hi, p_lo, p_hi, cap: int, deadline):
    """Leaf tiles (lo, hi, indices of the parts meeting the tile's interior) of a k-d split of
    the domain until each tile's grid has at most ``cap`` cells (or cannot be cut)."""
    stack = [(d_lo, d_hi, _meeting(np.arange(len(p_lo)), p_lo, p_hi, d_lo, d_hi))]
    while stack:
        _check_deadline(deadline, "the box decomposition")
        t_lo, t_hi, idx = stack.pop()
        cells = grid_cells(t_lo, t_hi, p_lo[idx], p_hi[idx])
        cut = _best_cut(t_lo, t_hi, idx, p_lo, p_hi, cells) if cells > cap else None
        if cut is None:
            yield t_lo, t_hi, idx
            continue
        k, c = cut
        left_hi, right_lo = t_hi.copy(), t_lo.copy()
        left_hi[k] = right_lo[k] = c
        stack.append((right_lo, t_hi, _meeting(idx, p_lo, p_hi, right_lo, t_hi)))
        stack.append((t_lo, left_hi, _meeting(idx, p_lo, p_hi, t_lo, left_hi)))


def _meeting(idx, p_lo, p_hi, t_lo, t_hi) -> np.ndarray:
    """The parts of ``idx`` that overlap the open tile (a part touching it only at a face
    occupies none of its cells)."""
    return idx[np.all((p_lo[idx] < t_hi) & (p_hi[idx] > t_lo), axis=1)]


def _best_cut(t_lo, t_hi, idx, p_lo, p_hi, cells: int) -> tuple[int, float] | None:
    """(axis, coordinate) of the median-face cut whose larger child grid is smallest; None
    when no cut makes both children smaller than the tile."""
    best, best_cells = None, cells
    for k in range(3):
        faces = np.concatenate([p_lo[idx, k], p_hi[idx, k]])
        faces = np.unique(faces[(faces > t_lo[k] + _TOL) & (faces < t_hi[k] - _TOL)])
        if len(faces) == 0:
            continue
        c = float(faces[len(faces) // 2])
        left_hi, right_lo = t_hi.copy(), t_lo.copy()
        left_hi[k] = right_lo[k] = c
        worst = 0
        for lo, hi in ((t_lo, left_hi), (right_lo, t_hi)):
            sub = _meeting(idx, p_lo, p_hi, lo, hi)
            worst = max(worst, grid_cells(lo, hi, p_lo[sub], p_hi[sub]))
        if worst < best_cells:
            best, best_cells = (k, c), worst
    return best


def _regrow(lo, hi, p_lo, p_hi, d_lo, d_hi, axes) -> tuple[np.ndarray, np.ndarray]:
    """Free boxes (B, 3) grown axis by axis in ``axes`` until a part or the domain stops each
    face; batched over boxes and parts. A box stays free: it only grows into space no part's
    cross-section meets."""
    lo, hi = lo.copy(), hi.copy()
    step = max(1, _PAIRS // max(len(p_lo), 1))
    for k in axes:
        j, m = [x for x in range(3) if x != k]
        for s in range(0, len(lo), step):
            bl, bh = lo[s : s + step], hi[s : s + step]
            # parts whose cross-section (axes j, m) meets the box's open cross-section
            cross = ((p_lo[None, :, j] < bh[:, None, j] - _TOL) & (p_hi[None, :, j] > bl[:, None, j] + _TOL)
                     & (p_lo[None, :, m] < bh[:, None, m] - _TOL) & (p_hi[None, :, m] > bl[:, None, m] + _TOL))
            ahead = cross & (p_lo[None, :, k] >= bh[:, None, k] - _TOL)
            behind = cross & (p_hi[None, :, k] <= bl[:, None, k] + _TOL)
            new_hi = np.min(np.where(ahead, p_lo[None, :, k], d_hi[k]), axis=1, initial=d_hi[k])
            new_lo = np.max(np.where(behind, p_hi[None, :, k], d_lo[k]), axis=1, initial=d_lo[k])
            bh[:, k] = np.maximum(bh[:, k], new_hi)   # faces within _TOL of a part never move back
            bl[:, k] = np.minimum(bl[:, k], new_lo)
    return lo, hi


def _maximal(lo, hi, deadline) -> tuple[np.ndarray, np.ndarray]:
    """The distinct boxes none of which lies in another (within _TOL), largest volume first."""
    lo, hi = np.unique(np.hstack([lo, hi]), axis=0).reshape(-1, 2, 3).transpose(1, 0, 2)
    order = np.argsort(-np.prod(hi - lo, axis=1), kind="stable")
    lo, hi = lo[order], hi[order]
    keep = np.ones(len(lo), dtype=bool)
    step = max(1, _PAIRS // max(len(lo), 1))
    for s in range(0, len(lo), step):
        _check_deadline(deadline, "the box decomposition")
        bl, bh = lo[s : s + step], hi[s : s + step]
        # inside[i, j]: box s+i lies in box j; only a box earlier in the order (as large or larger) removes it
        inside = np.all((lo[None] <= bl[:, None] + _TOL) & (bh[:, None] <= hi[None] + _TOL), axis=2)
        earlier = np.arange(len(lo))[None] < np.arange(s, s + len(bl))[:, None]
        keep[s : s + step] = ~np.any(inside & earlier, axis=1)
    return lo[keep], hi[keep]
