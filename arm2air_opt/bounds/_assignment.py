"""The shortest longest hop a chain can have with each hop held in a given free region.

For an assignment of regions to hops, the second-order cone program

    minimise    D
    subject to  ||x_{h+1} - x_h|| <= D           every hop (x_0 the gateway, x_{N+1} the target)
                A_h x_h <= b_h, A_h x_{h+1} <= b_h   each relay in the regions of both its hops
                lo <= x_i <= hi                  workspace box and altitude corridor

is the refinement NLP (``refine._nlp``) without the pairwise separation, and with its objective reduced
to the bottleneck, which falls as the longest hop grows. Every chain the NLP can reach with that
assignment is feasible here, so its longest hop is at least the optimum D*: a candidate
whose D* is no shorter than a verified chain's longest hop cannot raise the bottleneck, and one
whose program is infeasible, or whose D* is beyond reach (range or minimum rate), cannot give a
feasible chain at all (where IPOPT takes its many iterations to say so). Solved by Clarabel
directly, in a few milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._errors import InputError
from ..model._corridor_model import CorridorProblem

__all__ = ["AssignmentBound", "assignment_bound"]


@dataclass(frozen=True)
class AssignmentBound:
    """``longest_hop_m``: D* (``inf`` when no chain has that assignment, ``None`` when the solver
    could not tell); ``relays`` (N, 3): a chain that attains it, or None."""

    longest_hop_m: float | None
    relays: np.ndarray | None

    def cannot_beat(self, longest_hop_m: float) -> bool:
        """Whether no chain with this assignment has a longest hop shorter than ``longest_hop_m``
        (by more than the cone solver's tolerance)."""
        return self.longest_hop_m is not None and self.longest_hop_m >= longest_hop_m * (1 - 1e-7)


def assignment_bound(problem: CorridorProblem, assignment) -> AssignmentBound:
    """D* of the cone program above for ``assignment`` ((N+1,) region indices)."""
    import clarabel

    n = problem.n_relays
    try:
        assignment = np.asarray(assignment)
        ok = assignment.shape == (n + 1,) and np.issubdtype(assignment.dtype, np.integer) \
            and bool(np.all((assignment >= 0) & (assignment < problem.n_regions)))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError("assignment", assignment.tolist() if isinstance(assignment, np.ndarray) else assignment,
                         f"must be {n + 1} region indices in [0, {problem.n_regions})")
    A_reg, b_reg = problem.region_halfspaces(assignment)            # (N+1, F, 3), (N+1, F)
    d_col = 3 * n
    rows, rhs = [], []

    # each relay in the regions of its two hops: rows of the region, on the relay's columns
    for h in range(n + 1):
        real = np.any(A_reg[h] != 0.0, axis=1)                      # padding rows are 0 x <= 1
        for node in (h, h + 1):
            if 1 <= node <= n:
                block = np.zeros((int(real.sum()), 3 * n + 1))
                block[:, 3 * (node - 1):3 * node] = A_reg[h][real]
                rows.append(block)
                rhs.append(b_reg[h][real])
    eye = np.eye(3 * n, 3 * n + 1)
    lo, hi = np.tile(problem.lo, n), np.tile(problem.hi, n)
    rows += [eye, -eye]
    rhs += [hi, -lo]
    n_linear = sum(len(r) for r in rhs)

    # (D, x_{h+1} - x_h) in the cone, written s = rhs - row z
    ends = {0: problem.gateway, n + 1: problem.target}
    for h in range(n + 1):
        block = np.zeros((4, 3 * n + 1))
        block[0, d_col] = -1.0
        const = np.zeros(4)
        for node, sign in ((h + 1, 1.0), (h, -1.0)):
            if node in ends:
                const[1:] += sign * ends[node]
            else:
                block[1:, 3 * (node - 1):3 * node] = -sign * np.eye(3)
        rows.append(block)
        rhs.append(const)

    A = sp.csc_matrix(np.vstack(rows))
    b = np.concatenate(rhs)
    q = np.zeros(3 * n + 1)
    q[d_col] = 1.0
    cones = [clarabel.NonnegativeConeT(n_linear)] + [clarabel.SecondOrderConeT(4)] * (n + 1)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    try:
        sol = clarabel.DefaultSolver(sp.csc_matrix((3 * n + 1, 3 * n + 1)), q, A, b, cones, settings).solve()
    except Exception:       # a solver failure (a Rust panic arrives as an exception): no bound
        return AssignmentBound(None, None)
    status = str(sol.status)
    if status == "Solved":
        z = np.asarray(sol.x)
        return AssignmentBound(float(z[d_col]), z[:d_col].reshape(n, 3))
    if status == "PrimalInfeasible":
        return AssignmentBound(float("inf"), None)
    return AssignmentBound(None, None)
