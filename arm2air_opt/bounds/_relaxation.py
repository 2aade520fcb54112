"""A certificate from the corridor model's convex relaxation: no chain has a longest hop of at
most a threshold T.

Every chain whose longest hop is at most T has relay i within i T of the gateway and within
(N + 1 - i) T of the target, so hop h can only use the regions whose boxes come that close
(reach pruning at T, much tighter than at r_max when T is near the straight-line bound). On
that pruned model, the convex-hull form with its binaries relaxed to [0, 1] is the tightest
convex relaxation of the disjunction (the perspective of each region; for box regions its
projection, see ``_conic_mip``) and a second-order cone program. If it has no point with
D <= T, if pruning leaves a hop no region, or if its least D exceeds T, then the corridor
model has no chain with a longest hop of at most T: its optimum is above T. The pipeline's
quality gate asks for the T at which a verified chain would be good enough, at a fraction of
the cost of the mixed-integer search of a neighbourhood. The model is written in compact form
(each relay end in its region's box, the hull's projection on box regions), faster than the
full form with a copy of each relay end per region.

Rounding the relaxed solution to an assignment seldom beat the pipeline's chain, so it is not
done: here the relaxation certifies, it does not search.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from numbers import Real

import numpy as np
import scipy.sparse as sp

from .._errors import InputError
from ..model._conic_mip import ConicMIP, _cat, to_conic_mip
from ..model._corridor_model import CorridorProblem, _box_distance

__all__ = ["RelaxationBound", "reach_pruned", "relaxation_bound", "solve_relaxation"]

# The relaxation's least D must exceed T by this share to count: an interior-point optimum is
# accurate to about 1e-8 of the objective, so this keeps a near-tie from certifying.
_MARGIN = 1e-6
# Under a deadline, a pruned model of more (hop, region) pairs is not relaxed: Clarabel's first
# factorisation alone outlasts its time limit there (1,401 pairs: 1.9 s, 2,878: 5.4 s, 7,607: 27 s
# on a 252-building downtown), so the certificate would cost the solve its topology search.
_MAX_PAIRS = 2_000


@dataclass(frozen=True)
class RelaxationBound:
    """``certified``: no chain of the corridor model has a longest hop of at most
    ``threshold_m``; ``reason`` says why (``"reach"``: pruning leaves a hop no region;
    ``"relaxation"``) or why not. ``relaxed_m``: the relaxation's least longest hop (None where
    it has none or the solver could not tell)."""

    threshold_m: float
    certified: bool
    reason: str
    relaxed_m: float | None = None


def _checked_threshold(threshold_m) -> float:
    if isinstance(threshold_m, bool) or not isinstance(threshold_m, Real) or not np.isfinite(threshold_m) \
            or threshold_m <= 0:
        raise InputError("threshold_m", threshold_m, "must be a positive number of metres")
    return float(threshold_m)


def reach_pruned(problem: CorridorProblem, threshold_m: float) -> CorridorProblem:
    """``problem`` with every assignment dropped that no chain with hops of at most
    ``threshold_m`` could use (hop h starts h hops from the gateway, ends N - h from the target)."""
    threshold_m = _checked_threshold(threshold_m)
    d_g = _box_distance(problem.gateway, problem.region_lo, problem.region_hi)
    d_t = _box_distance(problem.target, problem.region_lo, problem.region_hi)
    hops = np.arange(problem.n_hops)[:, None]
    slack = 1e-9 * (1.0 + threshold_m)
    keep = (d_g[None] <= hops * threshold_m + slack) & (d_t[None] <= (problem.n_relays - hops) * threshold_m + slack)
    return problem.with_allowed(keep, f"{problem.restriction}; reach at {threshold_m:.6g} m")


def relaxation_bound(problem: CorridorProblem, threshold_m: float, deadline: float | None = None) -> RelaxationBound:
    """Whether the corridor model's optimum is provably above ``threshold_m`` (see the module
    docstring); a few tens of milliseconds on small maps, seconds on models of thousands of
    pairs. ``deadline`` (a ``time.perf_counter()`` instant): the cone program stops there and
    certifies nothing (reason ``"solver: out of time"``); a pruned model of more than
    ``_MAX_PAIRS`` pairs is then not relaxed at all (reason ``"skipped: ..."``)."""
    threshold_m = _checked_threshold(threshold_m)
    pruned = reach_pruned(problem, threshold_m)
    if pruned.empty_hops():
        return RelaxationBound(threshold_m, True, "reach")
    pairs = int(pruned.allowed.sum())
    if deadline is not None and pairs > _MAX_PAIRS:
        return RelaxationBound(threshold_m, False, f"skipped: {pairs} pairs, more than {_MAX_PAIRS} under a deadline")
    mip = to_conic_mip(pruned, "hull", compact=True)
    status, z = solve_relaxation(mip, deadline)
    if status not in ("solved", "infeasible", "out of time"):
        # Should Clarabel stall short of its tolerances on the compact form, the full one (a
        # copy per pair: the same relaxation, conditioned otherwise) is solved instead.
        mip = to_conic_mip(pruned, "hull")
        status, z = solve_relaxation(mip, deadline)
    if status == "infeasible":
        return RelaxationBound(threshold_m, True, "relaxation")
    if status != "solved":
        return RelaxationBound(threshold_m, False, "solver: " + status)
    relaxed = float(z[mip.d_index])
    if relaxed > threshold_m * (1 + _MARGIN):
        return RelaxationBound(threshold_m, True, "relaxation", relaxed)
    return RelaxationBound(threshold_m, False, "relaxation below the threshold", relaxed)


def solve_relaxation(mip: ConicMIP, deadline: float | None = None) -> tuple[str, np.ndarray | None]:
    """The continuous relaxation of ``mip`` (integrality dropped) by Clarabel: ("solved", z),
    ("infeasible", None) on a certificate of infeasibility, ("out of time", None) when the
    ``deadline`` (a ``time.perf_counter()`` instant) passed first, or (Clarabel's status, None)."""
    import clarabel

    if deadline is not None and time.perf_counter() >= deadline:
        return "out of time", None

    n = mip.n_vars
    eq = mip.row_lo == mip.row_hi
    up = ~eq & np.isfinite(mip.row_hi)
    down = ~eq & np.isfinite(mip.row_lo)
    has_ub, has_lb = np.isfinite(mip.ub), np.isfinite(mip.lb)
    if mip.ub_implied is not None:
        has_ub &= ~mip.ub_implied
    if mip.lb_implied is not None:
        has_lb &= ~mip.lb_implied
    # Clarabel's form: A z + s = b, s in the cones; a row a.z <= u is s = u - a.z >= 0.
    ub_cols, lb_cols = np.flatnonzero(has_ub), np.flatnonzero(has_lb)
    bound_cols = np.concatenate([ub_cols, lb_cols])
    bounds = sp.csr_matrix((np.concatenate([np.ones(len(ub_cols)), -np.ones(len(lb_cols))]),
                            (np.arange(len(bound_cols)), bound_cols)), shape=(len(bound_cols), n))
    # (z[t], G z + h) in the second-order cone: rows -z[t], then -G; built as one block, as
    # scipy's per-block overhead would otherwise cost as much as Clarabel's setup
    rows, cols, vals, cone_rhs, cones_t = [], [], [], [], []
    offset = 0
    for G, h, t in mip.cones:
        g = G.tocoo()
        rows += [[offset], g.row + offset + 1]
        cols += [[t], g.col]
        vals += [[-1.0], -g.data]
        cone_rhs += [[0.0], h]
        cones_t.append(clarabel.SecondOrderConeT(1 + G.shape[0]))
        offset += 1 + G.shape[0]
    cone_block = sp.csr_matrix((_cat(vals), (_cat(rows).astype(np.int64), _cat(cols).astype(np.int64))),
                               shape=(offset, n))
    A = sp.vstack([mip.M[eq], mip.M[up], -mip.M[down], bounds, cone_block], format="csc")
    b = np.concatenate([mip.row_hi[eq], mip.row_hi[up], -mip.row_lo[down], mip.ub[ub_cols], -mip.lb[lb_cols],
                        _cat(cone_rhs)])
    n_nonneg = int(up.sum() + down.sum() + len(bound_cols))
    cones = [clarabel.ZeroConeT(int(eq.sum())), clarabel.NonnegativeConeT(n_nonneg)] + cones_t
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    # Ten times the default regularisation: at the default, Clarabel sometimes stalled short of
    # its tolerances on the compact form.
    settings.static_regularization_constant = 1e-7
    if deadline is not None:
        settings.time_limit = max(deadline - time.perf_counter(), 1e-3)
    try:
        sol = clarabel.DefaultSolver(sp.csc_matrix((n, n)), np.asarray(mip.c, dtype=float), A, b, cones,
                                     settings).solve()
    except Exception as exc:         # a solver failure (a Rust panic arrives as an exception)
        return f"failed: {type(exc).__name__}", None
    status = str(sol.status)
    if status == "Solved":
        return "solved", np.asarray(sol.x)
    if status == "PrimalInfeasible":
        return "infeasible", None
    if status == "MaxTime":
        return "out of time", None
    return status, None
