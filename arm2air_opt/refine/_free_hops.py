"""The free-hop refinement: the last stage, in the verifier's geometry rather than the model's.

The corridor model holds each hop in one free region, so its optimum is only the optimum of
that restriction: a verified chain whose hops cross region boundaries can be shorter in its
longest hop (several per cent on cluttered maps). This stage grows a free convex polytope
around every hop of the chain (``corridors.hop_regions``: a trust box, one separating plane per
nearby building, and rows that let a hop turn about a box it touches: an edge row, exact, where
the box's nearest feature is an edge, else a pivot row), re-solves the refinement NLP with each
hop held there, grows the polytopes again around the moved hops, and goes on while a round
shortens the longest hop by at least ``_MIN_GAIN``. Each round's chain goes through the exact
verifier. A pivot row is a linearisation, and an edge row holds only while the edge stays the
box's nearest feature, so the relays at the ends of a hop with such rows move at most a step
per round (a trust region, ``_STEP_SHARE`` of r_max at first, grown by ``_STEP_GROW`` after
each verified round). Where a round's chain cuts a corner, the furthest share of its move that
verifies is kept (a batch of the verifier, no NLP), those relays' steps are halved, and after
``_HALVINGS`` halvings the hop gets planes alone (its polytope then holds it, exactly) until a
round verifies whole. A round that gains less than ``_MIN_GAIN`` ends the stage, and so does one
whose chain fails for another reason; the chain before it stands. Rounds at most:
``RefineOptions.free_hop_rounds``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..corridors._corridors import SOLVER_PAD_M
from ..corridors._hop_regions import HopRegions, hop_regions
from ..model._corridor_model import nearest_assignment
from ..scene._geometry import LOS_TOL_M, segments_blocked
from ..scene._metrics import evaluate_many

if TYPE_CHECKING:
    from ._context import Candidate, SolveContext

__all__ = ["free_hop_refinement"]

_MIN_GAIN = 2e-4        # a round that shortens the longest hop by less than this share ends the stage
_HALVINGS = 2           # step halvings of a hop's relays before the hop gets planes alone
_BACK_OFF = np.array([0.75, 0.5, 0.3, 0.15])     # shares of a round that cut a corner, tried in turn
_STEP_SHARE = 0.2
_STEP_GROW = 1.5


def _with_fallbacks(ctx: SolveContext, best: Candidate, grown: HopRegions) -> tuple[np.ndarray, np.ndarray]:
    """The polytopes' rows, with the corridor region in place for the hops that have none."""
    A, b = grown.A, grown.b
    if not grown.fallback:
        return A, b
    problem = ctx.problem
    assignment = best.assignment if best.assignment is not None else nearest_assignment(problem, best.chain)
    corridor_a, corridor_b = problem.region_halfspaces(assignment)
    width = max(A.shape[1], corridor_a.shape[1])
    A = np.concatenate([A, np.zeros((len(A), width - A.shape[1], 3))], axis=1)
    b = np.concatenate([b, np.ones((len(b), width - b.shape[1]))], axis=1)
    for h in grown.fallback:
        A[h], b[h] = 0.0, 1.0
        A[h, :corridor_a.shape[1]], b[h, :corridor_b.shape[1]] = corridor_a[h], corridor_b[h]
    return A, b


def _back_off(ctx: SolveContext, best: Candidate, found: Candidate, label: str) -> Candidate | None:
    """The verified chain furthest along the line from ``best`` to ``found`` (which failed the
    verifier) among ``_BACK_OFF`` shares, clear of the solver pad and shorter in its longest
    hop; else None.
    The hop lengths are convex along the line, so a share t keeps at most (1 - t) d(best) + t
    d(found): a gain in proportion."""
    scn = ctx.scenario
    steps = best.relays[None] + _BACK_OFF[:, None, None] * (found.relays - best.relays)[None]
    chains = np.stack([ctx.chain(r) for r in steps])
    with ctx.timed("verify"):
        batch = evaluate_many(scn, chains)
        # and clear of the solver pad too, as the NLP's chains are: the next round's planes
        # and pivot rows are grown from the padded buildings
        seg, _ = segments_blocked(chains[:, :-1].reshape(-1, 3), chains[:, 1:].reshape(-1, 3), scn.obstacles,
                                  LOS_TOL_M - scn.clearance_m - SOLVER_PAD_M)
    padded = np.ones(len(steps), dtype=bool)
    padded[seg // (scn.relays + 1)] = False
    ok = np.flatnonzero(batch.feasible & padded & (batch.d_max_m < (1 - _MIN_GAIN) * best.metrics.d_max_m))
    if not len(ok):
        return None
    return ctx.verify(label, steps[ok[0]], best.prior if best.prior is not None else best.relays, best.assignment)


def free_hop_refinement(ctx: SolveContext, best: Candidate | None) -> Candidate | None:
    """``best`` refined while its bottleneck rises (see the module docstring); the record
    says how many rounds gained and how much."""
    opts = ctx.options
    if best is None or not best.feasible or opts.free_hop_rounds == 0:
        return best
    start_c_bot = best.metrics.c_bot_bps
    r_max = ctx.scenario.r_max
    label = best.label if best.label.endswith(" + free hops") else best.label + " + free hops"
    gained = fallbacks = 0
    n = ctx.scenario.relays
    top_step = opts.free_hop_margin_share * r_max
    step = np.full(n, _STEP_SHARE * r_max)          # per relay, where a hop it ends has pivot rows
    # Hops that cut a corner since the last verified round, and how often: planes alone after
    # ``_HALVINGS`` cuts, until a round verifies (then they may pivot again, at the shorter step).
    planes_only = np.zeros(n + 1, dtype=bool)
    halvings = np.zeros(n + 1, dtype=np.int64)
    # the first round starts from the multipliers of the polish that gave ``best`` (those of its
    # rows that mean the same here), each later one from the round before
    duals = None if best.nlp is None else best.nlp.duals
    for _ in range(opts.free_hop_rounds):
        if ctx.out_of_time("free-hop refinement"):
            break
        with ctx.timed("hop_regions"):
            grown = hop_regions(ctx.scenario, best.chain, margin_m=top_step, max_planes=opts.free_hop_planes,
                                max_pivots=opts.free_hop_pivots, pivot_within_m=opts.free_hop_pivot_share * r_max,
                                no_pivots=planes_only)
        fallbacks += len(grown.fallback)
        A, b = _with_fallbacks(ctx, best, grown)
        pivoting = grown.pivots > 0
        limited = pivoting[:-1] | pivoting[1:]              # relay i ends hops i and i + 1
        reach = np.where(limited, step, np.inf)[:, None]
        lo, hi = np.maximum(grown.relay_lo, best.relays - reach), np.minimum(grown.relay_hi, best.relays + reach)
        found = ctx.polish_in(label, best.relays, A, b, best.prior if best.prior is not None else best.relays,
                              pivots=grown.pivot_rows, relay_box=(lo, hi), duals=duals)
        if found.nlp is not None and found.nlp.success:
            # this round's multipliers start the next round's NLP (where its shape matches), a
            # round that cut a corner too: its problem differs from the next one by a step
            duals = found.nlp.duals
        cut = ~found.metrics.hop_los & pivoting
        if not found.feasible and cut.any():
            # A pivot cut a corner: shorter steps for the relays at the hops it cut (after
            # ``_HALVINGS`` of them, planes alone there), and this round's share that verifies.
            ends = np.zeros(n + 2, dtype=bool)
            ends[np.flatnonzero(cut)] = ends[np.flatnonzero(cut) + 1] = True
            step[ends[1:-1]] /= 2.0
            halvings[cut] += 1
            planes_only |= halvings > _HALVINGS
            found = _back_off(ctx, best, found, label)
            if found is None:
                continue
        elif not found.feasible:
            break               # out for a reason that a shorter step does not mend
        else:
            step = np.minimum(step * _STEP_GROW, top_step)
            planes_only[:], halvings[:] = False, 0
        if found.metrics.d_max_m > (1 - _MIN_GAIN) * best.metrics.d_max_m:
            break
        best, gained = found, gained + 1
    rec = ctx.record
    rec.free_hop_rounds = (rec.free_hop_rounds or 0) + gained
    rec.free_hop_fallbacks = (rec.free_hop_fallbacks or 0) + fallbacks
    rec.free_hop_gain = (rec.free_hop_gain or 0.0) + (best.metrics.c_bot_bps / start_c_bot - 1.0
                                                     if start_c_bot > 0 else 0.0)
    return best
