"""The corridor model (``_corridor_model``) written as one backend-neutral mixed-integer
second-order-cone program, ``ConicMIP``, that every algebraic backend translates.

Each relay end lies in the bounding box of its hop's region by six rows over the binaries
(``_box_rows``): for a union of boxes that is the projection of the convex hull, so on box maps
(every generated map) no region needs a face row or a copy, and the big-M and hull forms are
one model, with far fewer rows and variables than per-face big-M rows or the hull's copies. A
face that a region's box does not imply (a polytope region) keeps a big-M row, or in hull form
a copy of the pair.

The rows are written a block at a time with numpy (one block per hop, and one for every relay
end at once), not one row at a time: the topology search writes a model on every call, and the
relaxation bound on every check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .._errors import InputError
from ._corridor_model import CorridorProblem

__all__ = ["ConicMIP", "FORMS", "to_conic_mip"]

FORMS = ("bigm", "hull")


@dataclass(frozen=True, eq=False)
class ConicMIP:
    """minimise c.z  s.t.  row_lo <= M z <= row_hi,  lb <= z <= ub,  z[integer] integral,
    and ||G_k z + h_k|| <= z[t_k] for every cone k.

    ``layout`` says where the model's quantities live in z: ``x`` (N, 3) indices of the
    relays, ``d`` the longest-hop index, ``y`` the (hop, region) pair of every binary.
    ``lb_implied`` / ``ub_implied`` (bool per variable, or None): the bounds that the rows and
    the other bounds already imply, which a continuous relaxation may leave out (its solver
    then has fewer rows, and is faster).
    ``copy_index`` (C, 3) and ``copy_of`` (C, 3): the hull form's copies of relay ends, each
    the (hop, relay, region) it copies; region -1 stands for all the end's box regions at once.
    """

    c: np.ndarray
    M: sp.csr_matrix
    row_lo: np.ndarray
    row_hi: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    integer: np.ndarray
    cones: tuple[tuple[sp.csr_matrix, np.ndarray, int], ...]
    x_index: np.ndarray
    d_index: int
    y_pairs: np.ndarray
    y_index: np.ndarray
    form: str
    info: dict = field(default_factory=dict)
    lb_implied: np.ndarray | None = None
    ub_implied: np.ndarray | None = None
    copy_index: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    copy_of: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))

    @property
    def n_vars(self) -> int:
        return int(self.c.size)

    @property
    def n_rows(self) -> int:
        return int(self.M.shape[0])

    def decode(self, z: np.ndarray, n_hops: int) -> tuple[np.ndarray, np.ndarray]:
        """(relays (N, 3), assignment (N+1,)) from a solution vector: each hop the region of
        its largest binary."""
        z = np.asarray(z, dtype=float)
        relays = z[self.x_index]
        assignment = np.full(n_hops, -1, dtype=int)
        values = z[self.y_index]
        for h in range(n_hops):
            mine = self.y_pairs[:, 0] == h
            assignment[h] = self.y_pairs[mine, 1][np.argmax(values[mine])]
        return relays, assignment

    def point(self, chain: np.ndarray, assignment: np.ndarray) -> np.ndarray:
        """z of a chain ((N+2, 3), gateway to target) with its assignment (region per hop): a
        point of the model where the chain is one of the corridor model's (a warm start)."""
        chain = np.asarray(chain, dtype=float)
        assignment = np.asarray(assignment, dtype=np.int64)
        z = np.zeros(self.n_vars)
        z[self.x_index] = chain[1:-1]
        z[self.d_index] = np.linalg.norm(np.diff(chain, axis=0), axis=1).max()
        z[self.y_index] = assignment[self.y_pairs[:, 0]] == self.y_pairs[:, 1]
        hop, relay, region = self.copy_of.T
        own = (region >= 0) & (region == assignment[hop])           # a polytope copy that holds its relay
        for k in np.flatnonzero(region < 0):                        # else the end's box copy holds it
            own[k] = not np.any(own & (hop == hop[k]) & (relay == relay[k]))
        z[self.copy_index[own]] = chain[1:-1][relay[own]]
        return z


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0)


class _Rows:
    """Sparse linear rows lo <= sum_j a_j z_j <= hi, appended a block at a time. A block gives
    each entry's row within the block, its column and its value."""

    def __init__(self):
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._vals: list[np.ndarray] = []
        self._lo: list[np.ndarray] = []
        self._hi: list[np.ndarray] = []
        self.count = 0

    def add(self, row, col, val, lo, hi) -> None:
        lo = np.asarray(lo, dtype=float)
        self._rows.append(np.asarray(row, dtype=np.int64).ravel() + self.count)
        self._cols.append(np.asarray(col, dtype=np.int64).ravel())
        self._vals.append(np.asarray(val, dtype=float).ravel())
        self._lo.append(lo)
        self._hi.append(np.broadcast_to(np.asarray(hi, dtype=float), lo.shape))
        self.count += lo.size

    def add_dense(self, cols: np.ndarray, vals: np.ndarray, lo, hi) -> None:
        """Rows of equal width: ``cols`` and ``vals`` (k, w)."""
        k, w = cols.shape
        self.add(np.repeat(np.arange(k), w), cols, vals, np.broadcast_to(np.asarray(lo, dtype=float), (k,)), hi)

    def matrix(self, n: int) -> sp.csr_matrix:
        return sp.csr_matrix((_cat(self._vals), (_cat(self._rows).astype(np.int64), _cat(self._cols).astype(np.int64))),
                             shape=(self.count, n))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return _cat(self._lo), _cat(self._hi)


def _overlap_rows(rows: _Rows, y_from: np.ndarray, y_to: np.ndarray, allowed_from: np.ndarray,
                  allowed_to: np.ndarray, adjacent: np.ndarray) -> None:
    """y_from[a] <= sum of y_to[b] over the allowed regions b that meet a, for every allowed
    region a of one hop (``y_*``: (R,) binary indices of the two hops, by region)."""
    regions = np.flatnonzero(allowed_from)
    k, b = np.nonzero(allowed_to[None, :] & adjacent[regions])
    rows.add(np.concatenate([np.arange(len(regions)), k]), np.concatenate([y_from[regions], y_to[b]]),
             np.concatenate([np.ones(len(regions)), -np.ones(len(k))]), np.full(len(regions), -np.inf), 0.0)


def _box_rows(rows: _Rows, target: np.ndarray, pair_end: np.ndarray, pair_y: np.ndarray, lo: np.ndarray,
              hi: np.ndarray) -> None:
    """sum_p lo_p y_p <= v_e <= sum_p hi_p y_p for every end e, over its pairs p: ``target`` (E, 3)
    holds the columns of v_e (a relay, or a copy), ``lo``/``hi`` (P, 3) each pair's box (pair p of
    end ``pair_end[p]``, binary ``pair_y[p]``). With one region per hop this puts v_e in the box of
    its region; and since a sum of boxes scaled by y is a box, these rows are the projection of
    the convex hull's copies: exact, and as tight as the hull without its copies. Rows by end,
    then axis, upper row before lower."""
    n_ends = len(target)
    upper = 2 * (3 * np.arange(n_ends)[:, None] + np.arange(3))                     # (E, 3); lower: +1
    ones = np.ones(3 * n_ends)
    rows.add(np.concatenate([upper.ravel(), upper.ravel() + 1, upper[pair_end].ravel(), upper[pair_end].ravel() + 1]),
             np.concatenate([target.ravel(), target.ravel(), np.repeat(pair_y, 3), np.repeat(pair_y, 3)]),
             np.concatenate([ones, ones, -hi.ravel(), -lo.ravel()]),
             np.tile([-np.inf, 0.0], 3 * n_ends), np.tile([0.0, np.inf], 3 * n_ends))


def _hull_rows(rows: _Rows, problem: CorridorProblem, first_copy: int, x_cols: np.ndarray,
               w_cols: np.ndarray | None, pair_end: np.ndarray, pair_region: np.ndarray, pair_y: np.ndarray,
               lo: np.ndarray, hi: np.ndarray, p: np.ndarray, f: np.ndarray) -> None:
    """The convex hull's copies of the pairs given: x_e = w_e + sum_p z_p over end e's pairs p,
    A_r z_p <= b_r y_p for the faces ``p``, ``f``, lo_p y_p <= z_p <= hi_p y_p (``lo``/``hi``
    (P, 3)). Pair p's copy is variables ``first_copy + 3 p + (0, 1, 2)``; ``x_cols`` (E, 3) the
    ends' relays, ``w_cols`` (E, 3) the copies of their box regions (None: no such copy)."""
    n_pairs = len(pair_end)
    copies = first_copy + 3 * np.arange(n_pairs)[:, None] + np.arange(3)           # (P, 3)
    r = pair_region[p]
    rows.add(np.repeat(np.arange(len(p)), 4), np.column_stack([copies[p], pair_y[p]]).ravel(),
             np.column_stack([problem.A[r, f], -problem.b[r, f]]).ravel(), np.full(len(p), -np.inf), 0.0)
    # the copies' boxes are _box_rows with one pair per "end"
    _box_rows(rows, copies, np.arange(n_pairs), pair_y, lo, hi)
    n_ends = len(x_cols)
    sums = np.arange(3 * n_ends).reshape(n_ends, 3)
    w_rows, w_cols = (sums[:0], sums[:0]) if w_cols is None else (sums, w_cols)
    rows.add(np.concatenate([sums.ravel(), w_rows.ravel(), sums[pair_end].ravel()]),
             np.concatenate([x_cols.ravel(), w_cols.ravel(), copies.ravel()]),
             np.concatenate([np.ones(3 * n_ends), -np.ones(w_rows.size), -np.ones(3 * n_pairs)]),
             np.zeros(3 * n_ends), 0.0)


def to_conic_mip(problem: CorridorProblem, form: str = "bigm", *, compact: bool = False) -> ConicMIP:
    """Write the corridor model as a ``ConicMIP`` in big-M or convex-hull form.

    ``compact``: each relay end in the bounding box of its hop's region by ``_box_rows``, and a
    face of its own only where that box does not imply it (a polytope region: a big-M row, or
    in hull form a copy of the pair). On box maps the two forms are then one model, with no
    face row and no copy. Otherwise (the default) every face is a big-M row, or every pair a
    copy in hull form. The relaxation bound takes the compact form (the same bound, faster);
    the mixed-integer backends keep the full form unless asked, as SCIP solves it faster.
    """
    if form not in FORMS:
        raise InputError("form", form, f"must be one of {list(FORMS)}")
    n, H = problem.n_relays, problem.n_hops
    allowed = problem.allowed
    pairs = np.argwhere(allowed)                              # (K, 2): (hop, region)
    n_x = 3 * n
    d_index = n_x
    y_index = n_x + 1 + np.arange(len(pairs))
    n_vars = n_x + 1 + len(pairs)
    lb = np.concatenate([np.tile(problem.lo, n), [0.0], np.zeros(len(pairs))])
    ub = np.concatenate([np.tile(problem.hi, n), [problem.r_max], np.ones(len(pairs))])
    x_index = np.arange(n_x).reshape(n, 3)
    y_of = np.full(allowed.shape, -1, dtype=np.int64)         # (hop, region) -> binary index
    y_of[pairs[:, 0], pairs[:, 1]] = y_index
    rows = _Rows()

    for h in range(H):                                        # one region per hop
        mine = y_of[h, allowed[h]]
        rows.add(np.zeros(len(mine)), mine, np.ones(len(mine)), [1.0], 1.0)
    for h in range(H - 1):                                    # consecutive regions overlap
        _overlap_rows(rows, y_of[h], y_of[h + 1], allowed[h], allowed[h + 1], problem.adjacent)
        _overlap_rows(rows, y_of[h + 1], y_of[h], allowed[h + 1], allowed[h], problem.adjacent)

    # Each relay i is the end of hop i-1 and the start of hop i: one (end, region) pair per
    # region its hop may use, ends in order, regions in order within an end.
    ends = np.array([(h, i) for h in range(H) for i in (h, h + 1) if 1 <= i <= n], dtype=np.int64).reshape(-1, 2)
    box_lo = np.clip(problem.region_lo, problem.lo, problem.hi)
    box_hi = np.clip(problem.region_hi, problem.lo, problem.hi)
    big_m = _big_m(problem)                                   # (R, F)
    # The faces a row must carry: not the padding, nor those the relay bounds keep (big-M 0:
    # a.x <= b on the whole relay box) and, compact, nor those the region's box keeps.
    binding = np.any(problem.A != 0, axis=2) & (big_m > 0)
    if compact:
        on_box = np.sum(np.maximum(problem.A * box_hi[:, None], problem.A * box_lo[:, None]), axis=2)
        binding &= on_box > problem.b + 1e-9 * (1.0 + np.abs(problem.b))
    copied = binding.any(axis=1) if compact else np.ones(problem.n_regions, dtype=bool)  # (R,): a hull copy
    pair_end, pair_region = np.nonzero(allowed[ends[:, 0]])  # (P,) each, by end then region
    pair_hop, pair_relay = ends[pair_end, 0], ends[pair_end, 1] - 1
    pair_y = y_of[pair_hop, pair_region]
    x_of_end = x_index[ends[:, 1] - 1]                        # (E, 3)
    extra_lb, extra_ub = [], []
    copy_index = copy_of = np.zeros((0, 3), dtype=np.int64)
    if form == "bigm" or not copied[pair_region].any():
        if compact:
            _box_rows(rows, x_of_end, pair_end, pair_y, box_lo[pair_region], box_hi[pair_region])
        p, f = np.nonzero(binding[pair_region])               # A_r x <= b_r + m (1 - y)
        if len(p):
            r = pair_region[p]
            m = big_m[r, f]
            cols = np.column_stack([x_index[pair_relay[p]], pair_y[p]])
            rows.add_dense(cols, np.column_stack([problem.A[r, f], m]), -np.inf, problem.b[r, f] + m)
    else:
        n_ends, first_copy = len(ends), n_vars
        w_cols = copy_of_w = None
        if compact:                         # each end's box regions share one copy w_e
            w_cols = first_copy + np.arange(3 * n_ends).reshape(n_ends, 3)
            copy_of_w = np.column_stack([ends[:, 0], ends[:, 1] - 1, np.full(n_ends, -1)])
            boxed = ~copied[pair_region]
            _box_rows(rows, w_cols, pair_end[boxed], pair_y[boxed], box_lo[pair_region[boxed]],
                      box_hi[pair_region[boxed]])
            first_copy += 3 * n_ends
        mine = np.flatnonzero(copied[pair_region])            # the pairs with a copy of their own
        p, f = np.nonzero(binding[pair_region[mine]])
        lo, hi = ((box_lo[pair_region[mine]], box_hi[pair_region[mine]]) if compact else
                  (np.tile(problem.lo, (len(mine), 1)), np.tile(problem.hi, (len(mine), 1))))
        _hull_rows(rows, problem, first_copy, x_of_end, w_cols, pair_end[mine], pair_region[mine], pair_y[mine],
                   lo, hi, p, f)
        copy_of = np.column_stack([pair_hop[mine], pair_relay[mine], pair_region[mine]])
        if copy_of_w is not None:
            copy_of = np.vstack([copy_of_w, copy_of])
        copy_index = n_vars + np.arange(3 * len(copy_of)).reshape(-1, 3)
        extra_lb = [np.tile(np.minimum(problem.lo, 0.0), len(copy_of))]
        extra_ub = [np.tile(np.maximum(problem.hi, 0.0), len(copy_of))]
        n_vars += 3 * len(copy_of)
    lb = np.concatenate([lb, *extra_lb])
    ub = np.concatenate([ub, *extra_ub])
    # y <= 1 follows from one region per hop and y >= 0; a copy's bounds from its box rows
    # with y in [0, 1] (and one region per hop).
    ub_implied = np.zeros(n_vars, dtype=bool)
    ub_implied[y_index] = True
    lb_implied = np.zeros(n_vars, dtype=bool)
    lb_implied[n_x + 1 + len(pairs):] = ub_implied[n_x + 1 + len(pairs):] = True

    cones = []
    for h in range(H):                                        # ||x_{h+1} - x_h|| <= D
        offset = np.zeros(3)
        cols, vals = [], []
        for node, sign in ((h + 1, 1.0), (h, -1.0)):
            if node == 0:
                offset += sign * problem.gateway
            elif node == n + 1:
                offset += sign * problem.target
            else:
                cols.append(x_index[node - 1])
                vals.append(np.full(3, sign))
        rows_g = np.tile(np.arange(3), len(cols))
        G = sp.csr_matrix((np.concatenate(vals) if vals else np.zeros(0),
                           (rows_g, np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64))),
                          shape=(3, n_vars))
        cones.append((G, offset, d_index))

    c = np.zeros(n_vars)
    c[d_index] = 1.0
    integer = np.zeros(n_vars, dtype=bool)
    integer[y_index] = True
    row_lo, row_hi = rows.bounds()
    return ConicMIP(
        c=c, M=rows.matrix(n_vars), row_lo=row_lo, row_hi=row_hi, lb=lb, ub=ub,
        integer=integer, cones=tuple(cones), x_index=x_index, d_index=d_index, y_pairs=pairs,
        y_index=y_index, form=form,
        info={"binaries": len(pairs), "variables": n_vars, "rows": rows.count, "cones": H},
        lb_implied=lb_implied, ub_implied=ub_implied, copy_index=copy_index, copy_of=copy_of,
    )


def _big_m(problem: CorridorProblem) -> np.ndarray:
    """Tightest big-M per region row over the relay bounds box: max_x a.x - b >= 0."""
    A, b = problem.A, problem.b
    top = np.sum(np.maximum(A * problem.hi, A * problem.lo), axis=2)     # (R, F)
    return np.maximum(top - b, 0.0)
