"""The corridor model (``_corridor_model``) written as one backend-neutral mixed-integer
second-order-cone program, ``ConicMIP``, that every algebraic backend translates.

The rows are written a block at a time with numpy (one block per hop, and one for every relay
end at once), not one row at a time: on the full comm-holdout maps (348 assignments and 3,283
big-M rows on the first) the writer takes 2.8 ms in big-M form and 3.3 ms in hull form, where
writing row by row took 60 ms and 91 ms. The topology search writes a model on every call,
and the relaxation bound on every check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ._corridor_model import CorridorProblem
from ._errors import InputError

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
    then has fewer rows: 22 ms a solve instead of 30-41 ms on the pipeline's relaxations).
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


def _hull_rows(rows: _Rows, problem: CorridorProblem, first_copy: int, x_index: np.ndarray, ends: np.ndarray,
               pair_end: np.ndarray, pair_region: np.ndarray, pair_y: np.ndarray, p: np.ndarray,
               f: np.ndarray) -> None:
    """The convex hull's rows for every relay end at once: x_i = sum_r z_{h,r,i}, A_r z <= b_r y,
    lo y <= z <= hi y. Pair k's copy z is variables ``first_copy + 3 k + (0, 1, 2)``. Rows as the
    ends come: per pair its faces' rows, then its six bound rows; then the end's three sum rows."""
    n_pairs = len(pair_end)
    copies = first_copy + 3 * np.arange(n_pairs)[:, None] + np.arange(3)           # (P, 3)
    faces = np.bincount(p, minlength=n_pairs)                                      # face rows per pair
    size = faces + 6
    # each pair's first row: the rows of the pairs before it, and three sum rows per earlier end
    first = np.cumsum(size) - size + 3 * pair_end
    face_row = first[p] + np.arange(len(p)) - (np.cumsum(faces) - faces)[p]
    r = pair_region[p]
    row_of = [np.repeat(face_row, 4)]
    col_of = [np.column_stack([copies[p], pair_y[p]]).ravel()]
    val_of = [np.column_stack([problem.A[r, f], -problem.b[r, f]]).ravel()]
    # z[d] - hi[d] y <= 0 and z[d] - lo[d] y >= 0, rows first + faces + 2d (+1)
    bound_row = (first + faces)[:, None] + np.arange(6)[None, :]                   # (P, 6)
    dim = np.tile(np.repeat(np.arange(3), 2), (n_pairs, 1))
    upper = np.tile([True, False], (n_pairs, 3))
    coef = np.where(upper, -problem.hi[dim], -problem.lo[dim])
    row_of.append(np.repeat(bound_row.ravel(), 2))
    col_of.append(np.column_stack([np.take_along_axis(copies, dim, axis=1).ravel(), np.repeat(pair_y, 6)]).ravel())
    val_of.append(np.column_stack([np.ones(coef.size), coef.ravel()]).ravel())
    # the end's sum rows come after its last pair's rows
    n_ends = len(ends)
    end_rows = np.bincount(pair_end, weights=size, minlength=n_ends).astype(np.int64)
    sum_first = np.cumsum(end_rows) + 3 * np.arange(n_ends)                        # (E,)
    sum_row = sum_first[:, None] + np.arange(3)                                    # (E, 3)
    row_of += [sum_row.ravel(), (sum_first[pair_end][:, None] + np.arange(3)).ravel()]
    col_of += [x_index[ends[:, 1] - 1].ravel(), copies.ravel()]
    val_of += [np.ones(3 * n_ends), -np.ones(3 * n_pairs)]
    total = int(size.sum()) + 3 * n_ends
    lo = np.full(total, -np.inf)
    hi = np.zeros(total)
    lo[bound_row[~upper]] = 0.0
    hi[bound_row[~upper]] = np.inf
    lo[sum_row.ravel()] = 0.0
    rows.add(np.concatenate(row_of), np.concatenate(col_of), np.concatenate(val_of), lo, hi)


def to_conic_mip(problem: CorridorProblem, form: str = "bigm") -> ConicMIP:
    """Write the corridor model as a ``ConicMIP`` in big-M or convex-hull form."""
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
    big_m = _big_m(problem)                                   # (R, F)
    # A face that the relay bounds already keep (big-M 0: a.x <= b on the whole box) needs
    # no row; on box maps that is every region face on the altitude limits (364 of 912 faces
    # on planning-test 30006).
    binding = np.any(problem.A != 0, axis=2) & (big_m > 0)
    pair_end, pair_region = np.nonzero(allowed[ends[:, 0]])  # (P,) each, by end then region
    pair_hop, pair_relay = ends[pair_end, 0], ends[pair_end, 1] - 1
    pair_y = y_of[pair_hop, pair_region]
    p, f = np.nonzero(binding[pair_region])                   # the faces of each pair, in order
    if form == "bigm":                                        # A_r x <= b_r + m (1 - y)
        r = pair_region[p]
        m = big_m[r, f]
        cols = np.column_stack([x_index[pair_relay[p]], pair_y[p]])
        rows.add_dense(cols, np.column_stack([problem.A[r, f], m]), -np.inf, problem.b[r, f] + m)
        extra_lb, extra_ub = [], []
    else:
        _hull_rows(rows, problem, n_vars, x_index, ends, pair_end, pair_region, pair_y, p, f)
        extra_lb = [np.tile(np.minimum(problem.lo, 0.0), len(pair_end))]
        extra_ub = [np.tile(np.maximum(problem.hi, 0.0), len(pair_end))]
        n_vars += 3 * len(pair_end)
    lb = np.concatenate([lb, *extra_lb])
    ub = np.concatenate([ub, *extra_ub])
    # y <= 1 follows from one region per hop and y >= 0; a hull copy's bounds from
    # lo y <= z <= hi y with y in [0, 1].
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
        lb_implied=lb_implied, ub_implied=ub_implied,
    )


def _big_m(problem: CorridorProblem) -> np.ndarray:
    """Tightest big-M per region row over the relay bounds box: max_x a.x - b >= 0."""
    A, b = problem.A, problem.b
    top = np.sum(np.maximum(A * problem.hi, A * problem.lo), axis=2)     # (R, F)
    return np.maximum(top - b, 0.0)
