"""The corridor model (``_corridor_model``) written as one backend-neutral mixed-integer
second-order-cone program, ``ConicMIP``, that every algebraic backend translates.

The rows are written a block at a time with numpy (one block per hop or per relay end), not
one row at a time: on a full comm-holdout map (348 assignments, 3,283 big-M rows) that took
the writer from 60 ms to 7 ms (the hull form: 91 ms to 13 ms), and the topology search
writes a model on every call.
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

    # Each relay i is the end of hop i-1 and the start of hop i.
    ends = [(h, i) for h in range(H) for i in (h, h + 1) if 1 <= i <= n]
    big_m = _big_m(problem)                                   # (R, F)
    # A face that the relay bounds already keep (big-M 0: a.x <= b on the whole box) needs
    # no row; on box maps that is every region face on the altitude limits (364 of 912 faces
    # on planning-test 30006).
    binding = np.any(problem.A != 0, axis=2) & (big_m > 0)
    extra_lb, extra_ub = [], []
    for h, i in ends:
        regions = np.flatnonzero(allowed[h])
        j, f = np.nonzero(binding[regions])                   # the faces of each region, in order
        r = regions[j]
        if form == "bigm":                                    # A_r x <= b_r + m (1 - y)
            m = big_m[r, f]
            cols = np.column_stack([np.broadcast_to(x_index[i - 1], (len(r), 3)), y_of[h, r]])
            rows.add_dense(cols, np.column_stack([problem.A[r, f], m]), -np.inf, problem.b[r, f] + m)
            continue
        # Convex hull: x_i = sum_r z_{h,r,i}, A_r z <= b_r y, lo y <= z <= hi y. Per region: its
        # faces' rows, then the six bound rows; then the three rows of the sum.
        copies = n_vars + 3 * np.arange(len(regions))[:, None] + np.arange(3)      # (J, 3)
        n_vars += copies.size
        extra_lb.append(np.tile(np.minimum(problem.lo, 0.0), len(regions)))
        extra_ub.append(np.tile(np.maximum(problem.hi, 0.0), len(regions)))
        faces = binding[regions].sum(axis=1)
        first = np.cumsum(faces + 6) - (faces + 6)                                   # each region's first row
        face_row = first[j] + np.arange(len(j)) - (np.cumsum(faces) - faces)[j]
        y = y_of[h, regions]
        rows_in = np.repeat(face_row, 4)
        cols = np.column_stack([copies[j], y[j]]).ravel()
        vals = np.column_stack([problem.A[r, f], -problem.b[r, f]]).ravel()
        lo = np.full(int(faces.sum() + 6 * len(regions)), -np.inf)
        hi = np.zeros_like(lo)
        # z[d] - hi[d] y <= 0 and z[d] - lo[d] y >= 0, rows first + faces + 2d (+1)
        bound_row = (first + faces)[:, None] + np.arange(6)[None, :]                  # (J, 6)
        dim = np.tile(np.repeat(np.arange(3), 2), (len(regions), 1))
        upper = np.tile([True, False], (len(regions), 3))
        coef = np.where(upper, -problem.hi[dim], -problem.lo[dim])
        rows_in = np.concatenate([rows_in, np.repeat(bound_row.ravel(), 2)])
        cols = np.concatenate([cols, np.column_stack([np.take_along_axis(copies, dim, axis=1).ravel(),
                                                      np.repeat(y, 6)]).ravel()])
        vals = np.concatenate([vals, np.column_stack([np.ones(coef.size), coef.ravel()]).ravel()])
        lo[bound_row[~upper]] = 0.0
        hi[bound_row[~upper]] = np.inf
        rows.add(rows_in, cols, vals, lo, hi)
        sum_cols = np.column_stack([x_index[i - 1][:, None], copies.T])                # (3, 1 + J)
        sum_vals = np.column_stack([np.ones(3), -np.ones((3, len(regions)))])
        rows.add_dense(sum_cols, sum_vals, 0.0, 0.0)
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
