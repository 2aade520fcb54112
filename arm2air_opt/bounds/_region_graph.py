"""A certificate from the region graph: no chain of the corridor model has a longest hop of at
most a threshold T.

A chain of the model picks a region per hop, consecutive regions overlapping, and puts both
ends of hop h in its region. For each hop h and region r this keeps two boxes that hold every
position the hop's start x_h and end x_{h+1} can take in such a chain with every hop at most T
long (in box ``r``, x_h within h T of the gateway and N + 1 - h hops of T from the target), and
shrinks them by propagation, each step exact for boxes:

- along a hop, its end lies within T of its start: the end box becomes the bounding box of
  its part within T of the start box (and the start box likewise);
- at a relay, hop h's end is hop h + 1's start: for each pair of overlapping regions the two
  boxes meet in a box, and each side becomes the bounding box of its pairs' meets (the next
  hop's end is first cut to within T of each meet, and the union taken after);
- a box that becomes empty drops its region from its hop.

The sweeps run from the gateway to the target and back, until a hop is left with no region,
the boxes settle (a sweep that changes nothing) or the sweeps allowed are done. If some hop is
left with no region, no chain has all hops of at most T, so the corridor model's optimum is
above T. Every step only drops points that no such chain uses, so this holds for every box
region; a polytope region (Iris) enters as its bounding box, which keeps the bound valid and
makes it looser.

Unlike the convex relaxation (``relaxation_bound``), whose relay may stand in a blend of
regions, each box here belongs to one region, and a topology must be connected region by
region: on most test maps the tighter bound of the two, and a check takes milliseconds (numpy,
one step per hop and direction over the overlapping pairs of allowed regions); both, per map
and sweep count: ``python -m studies.bench_bounds``.
Separation between relays, which the model leaves to the NLP, is not used: a bound without
it is still a bound.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import numpy as np

from .._errors import InputError
from ..model._corridor_model import CorridorProblem, neighbours, overlapping_pairs
from ._relaxation import _checked_threshold

__all__ = ["RegionGraphBound", "RegionGraphChecks", "region_graph_bound"]

# Every comparison leans towards "a chain may exist" by this much (metres, and a share of T),
# so that rounding never certifies a threshold that a chain meets within the model's
# tolerances (the backends meet constraints to about 1e-6 m).
_TOL_M = 1e-6
_TOL_SHARE = 1e-9
_SWEEPS = 8
# The boxes count as settled once a sweep shrinks their summed edge lengths by no more than
# this (metres).
_SETTLED_M = 1e-3


@dataclass(frozen=True)
class RegionGraphBound:
    """``certified``: no chain of the corridor model has a longest hop of at most
    ``threshold_m``; ``emptied_hop``: the hop left without a region (None where not certified);
    ``sweeps``: the sweeps run; ``settled``: the last sweep shrank the boxes by at most a
    millimetre in all (their fixed point, or as good as), so that no more are run (always so
    where certified)."""

    threshold_m: float
    certified: bool
    emptied_hop: int | None = None
    sweeps: int = 0
    settled: bool = True


def region_graph_bound(problem: CorridorProblem, threshold_m: float, *, sweeps: int = _SWEEPS) -> RegionGraphBound:
    """Whether the corridor model's optimum is provably above ``threshold_m`` (see the module
    docstring), by at most ``sweeps`` forward-backward sweeps (each a few milliseconds)."""
    return RegionGraphChecks(problem).check(threshold_m, sweeps=sweeps)


class RegionGraphChecks:
    """The region-graph checks of one corridor problem: a threshold asked for again with more
    sweeps goes on where its propagation stopped, so that a quick check can be deepened later
    at the cost of the sweeps it lacked; a new threshold below one already checked starts from
    the boxes of the nearest above it."""

    def __init__(self, problem: CorridorProblem):
        self.problem = problem
        self._runs: dict[float, _Propagation] = {}

    def check(self, threshold_m: float, *, sweeps: int = _SWEEPS, deadline: float | None = None) -> RegionGraphBound:
        """``deadline`` (a ``time.perf_counter()`` instant): the propagation stops there, between
        two relay steps, certifying nothing it has not yet; a later check goes on from there."""
        threshold_m = _checked_threshold(threshold_m)
        if isinstance(sweeps, bool) or not isinstance(sweeps, (int, np.integer)) or sweeps < 1:
            raise InputError("sweeps", sweeps, "must be a positive integer")
        run = self._runs.get(threshold_m)
        if run is None and deadline is not None and time.perf_counter() > deadline:
            return RegionGraphBound(threshold_m, False, sweeps=0, settled=False)    # not even begun
        if run is None:
            above = [t for t in self._runs if t > threshold_m]
            if above:
                # Every chain with hops of at most T has hops of at most any T0 > T, so the boxes
                # of T0 hold it: the propagation starts from them, cut to T's reach.
                run = self._runs[min(above)].narrowed(threshold_m)
            else:
                run = _Propagation(self.problem, threshold_m, neighbours(self.problem))
            self._runs[threshold_m] = run
        run.run(int(sweeps), deadline)
        return RegionGraphBound(threshold_m, run.emptied is not None, run.emptied, run.sweeps, run.settled)


class _OutOfTime(Exception):
    """A propagation step found its deadline passed."""


def _check(deadline: float | None) -> None:
    if deadline is not None and time.perf_counter() > deadline:
        raise _OutOfTime


def _near_part(lo, hi, near_lo, near_hi, radius):
    """The bounding box of the points of box (lo, hi) within ``radius`` of box (near_lo,
    near_hi), row by row, and which rows have any. Along axis k the box reaches as far as the
    radius left after the gaps on the other axes allows: exact for boxes."""
    gap = np.maximum(np.maximum(near_lo - hi, lo - near_hi), 0.0)
    gap2 = gap * gap
    total = gap2.sum(axis=1, keepdims=True)
    left = np.sqrt(np.maximum(radius * radius - (total - gap2), 0.0))
    out_lo = np.maximum(lo, near_lo - left)
    out_hi = np.minimum(hi, near_hi + left)
    ok = (total[:, 0] <= radius * radius) & np.all(out_lo <= out_hi + _TOL_M, axis=1)
    return out_lo, np.maximum(out_hi, out_lo), ok


def _union_sorted(keys, lo, hi, size):
    """Per index in range(size), the bounding box of the rows with that key (empty: lo > hi);
    ``keys`` ascending, so that each key's rows are one run (``reduceat``: ``ufunc.at`` took
    most of a check's time on a city of a thousand regions)."""
    out_lo = np.full((size, 3), np.inf)
    out_hi = np.full((size, 3), -np.inf)
    if len(keys):
        starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
        out_lo[keys[starts]] = np.minimum.reduceat(lo, starts, axis=0)
        out_hi[keys[starts]] = np.maximum.reduceat(hi, starts, axis=0)
    return out_lo, out_hi


def _subset(pairs, mask):
    """The pairs (i, j, by_j) where ``mask``, still ordered by i and, through by_j, by j."""
    i, j, by_j = pairs
    renumbered = np.cumsum(mask) - 1
    return i[mask], j[mask], renumbered[by_j[mask[by_j]]]


class _Propagation:
    """The boxes of one threshold. Hop h keeps its allowed regions ``regions[h]`` and, per region,
    a start box and an end box; a region whose boxes are empty is dropped. ``pairs[h]``: the
    overlapping pairs of hop h's and hop h + 1's regions whose boxes may still meet (the boxes
    only shrink, so a pair that did not meet never does), as local indices."""

    def __init__(self, problem: CorridorProblem, threshold_m: float, adj):
        self.T = threshold_m * (1 + _TOL_SHARE) + _TOL_M
        T, H = self.T, problem.n_hops
        g, t = problem.gateway, problem.target
        self.gateway, self.target = g, t
        self.regions, self.start, self.end = [], [], []
        for h in range(H):
            regions = np.flatnonzero(problem.allowed[h])
            lo, hi = problem.region_lo[regions] - _TOL_M, problem.region_hi[regions] + _TOL_M
            start = self._within_reach(lo, hi, g, h * T, t, (H - h) * T)
            end = self._within_reach(lo, hi, g, (h + 1) * T, t, (H - h - 1) * T)
            if h == 0:
                start = (np.repeat(g[None], len(regions), 0), np.repeat(g[None], len(regions), 0), start[2])
            if h == H - 1:
                end = (np.repeat(t[None], len(regions), 0), np.repeat(t[None], len(regions), 0), end[2])
            keep = start[2] & end[2]
            self.regions.append(regions[keep])
            self.start.append((start[0][keep], start[1][keep]))
            self.end.append((end[0][keep], end[1][keep]))
        self.pairs = [overlapping_pairs(adj, self.regions[h], self.regions[h + 1], problem.n_regions)
                      for h in range(H - 1)]
        self.emptied = next((h for h in range(H) if len(self.regions[h]) == 0), None)
        self.settled = self.emptied is not None
        self.sweeps = 0
        self._last_extent = self._extent()

    def narrowed(self, threshold_m: float) -> "_Propagation":
        """A propagation of a threshold below this one's, from this one's boxes (they hold every
        point its chains use) cut to its reach from the gateway and the target; this one is
        left as it is (its arrays are replaced, never written in place)."""
        run = copy.copy(self)
        run.T = threshold_m * (1 + _TOL_SHARE) + _TOL_M
        run.regions, run.start, run.end, run.pairs = list(self.regions), list(self.start), list(self.end), \
            list(self.pairs)
        H, g, t = len(run.regions), run.gateway, run.target
        for h in range(H):
            lo, hi, ok_start = self._within_reach(*run.start[h], g, h * run.T, t, (H - h) * run.T)
            run.start[h] = (lo, hi)
            lo, hi, ok_end = self._within_reach(*run.end[h], g, (h + 1) * run.T, t, (H - h - 1) * run.T)
            run.end[h] = (lo, hi)
            run._keep(h, ok_start & ok_end)
        run.emptied = next((h for h in range(H) if len(run.regions[h]) == 0), None)
        run.settled = run.emptied is not None
        run.sweeps = 0
        run._last_extent = run._extent()
        return run

    @staticmethod
    def _within_reach(lo, hi, g, from_gateway, t, from_target):
        lo, hi, ok = _near_part(lo, hi, g[None], g[None], from_gateway)
        lo, hi, ok_t = _near_part(lo, hi, t[None], t[None], from_target)
        return lo, hi, ok & ok_t

    def run(self, sweeps: int, deadline: float | None = None) -> None:
        """Sweep until ``sweeps`` sweeps are done in all, a hop is left without a region
        (``emptied``), the boxes settle (``settled``) or the deadline passes (a sweep cut short
        leaves valid boxes, is not counted and settles nothing)."""
        H = len(self.regions)
        while self.emptied is None and not self.settled and self.sweeps < sweeps:
            try:
                self.emptied = self._sweep(H, deadline)
            except _OutOfTime:
                return
            self.sweeps += 1
            # A sweep that left the boxes as they were has reached the fixed point, where no
            # later sweep can empty a hop; one that shrank them by a millimetre in all is
            # taken for it (only a certificate can be lost so, never given wrongly).
            before, self._last_extent = self._last_extent, self._extent()
            self.settled = self.emptied is not None or before - self._last_extent <= _SETTLED_M

    def _sweep(self, H: int, deadline: float | None = None) -> int | None:
        """One sweep from the gateway to the target and back: the first hop left without a
        region, or None; raises ``_OutOfTime`` between relay steps once past ``deadline``."""
        self._along(0, forward=True)
        for h in range(H - 1):
            _check(deadline)
            if (emptied := self._relay(h, forward=True)) is not None:
                return emptied
        self._along(H - 1, forward=False)
        for h in range(H - 2, -1, -1):
            _check(deadline)
            if (emptied := self._relay(h, forward=False)) is not None:
                return emptied
        return None

    def _extent(self) -> float:
        """The summed edge lengths of every box (metres): it only falls, sweep by sweep."""
        return float(sum((hi - lo).sum() for boxes in (self.start, self.end) for lo, hi in boxes))

    def _along(self, h: int, forward: bool) -> None:
        """Hop h's end cut to within T of its start (forward), or its start to within T of its end."""
        (s_lo, s_hi), (e_lo, e_hi) = self.start[h], self.end[h]
        if forward:
            lo, hi, ok = _near_part(e_lo, e_hi, s_lo, s_hi, self.T)
            self.end[h] = (lo, hi)
        else:
            lo, hi, ok = _near_part(s_lo, s_hi, e_lo, e_hi, self.T)
            self.start[h] = (lo, hi)
        self._keep(h, ok)

    def _relay(self, h: int, forward: bool) -> int | None:
        """The relay between hops h and h + 1: both sides cut to the pairs' meets, then the far
        hop's other end (h + 1's end going forward, h's start going back) to within T of each
        meet. Returns the hop left empty, if any."""
        (e_lo, e_hi), (s_lo, s_hi) = self.end[h], self.start[h + 1]
        i, j, by_j = self.pairs[h]
        lo, hi = np.maximum(e_lo[i], s_lo[j]), np.minimum(e_hi[i], s_hi[j])
        meet = np.all(lo <= hi + _TOL_M, axis=1)
        if not meet.all():
            self.pairs[h] = i, j, by_j = _subset(self.pairs[h], meet)
            lo, hi = lo[meet], hi[meet]
        if len(i) == 0:
            return h if forward else h + 1
        hi = np.maximum(hi, lo)
        self.end[h] = _union_sorted(i, lo, hi, len(self.regions[h]))
        self.start[h + 1] = _union_sorted(j[by_j], lo[by_j], hi[by_j], len(self.regions[h + 1]))
        # The far end within T of each meet, and within reach of its own end point (the
        # order of the cuts matters to a box: cutting again per pair keeps the bound tight),
        # then the union.
        H = len(self.regions)
        if forward:         # hop h + 1's end, x_{h+2}: N - h - 1 hops from the target
            far, side, index, anchor, reach = h + 1, self.end[h + 1], j, self.target, (H - h - 2) * self.T
        else:               # hop h's start, x_h: h hops from the gateway
            far, side, index, anchor, reach = h, self.start[h], i, self.gateway, h * self.T
        f_lo, f_hi, ok = _near_part(side[0][index], side[1][index], lo, hi, self.T)
        f_lo, f_hi, ok_reach = _near_part(f_lo, f_hi, anchor[None], anchor[None], reach)
        ok &= ok_reach
        rows = by_j[ok[by_j]] if forward else np.flatnonzero(ok)      # ordered by the far hop's region
        cut = _union_sorted(index[rows], f_lo[rows], f_hi[rows], len(self.regions[far]))
        if forward:
            self.end[far] = cut
        else:
            self.start[far] = cut
        for hop in (h, h + 1):
            (a_lo, a_hi), (b_lo, b_hi) = self.start[hop], self.end[hop]
            self._keep(hop, np.all(a_lo <= a_hi, axis=1) & np.all(b_lo <= b_hi, axis=1))
        for hop in ((h + 1, h) if forward else (h, h + 1)):
            if len(self.regions[hop]) == 0:
                return hop
        return None

    def _keep(self, h: int, keep: np.ndarray) -> None:
        """Drop hop h's regions where not ``keep``, and the pairs they were in."""
        if keep.all():
            return
        self.regions[h] = self.regions[h][keep]
        self.start[h] = (self.start[h][0][keep], self.start[h][1][keep])
        self.end[h] = (self.end[h][0][keep], self.end[h][1][keep])
        renumbered = np.cumsum(keep) - 1
        if h >= 1:              # hop h's regions are the j side of relay h - 1
            i, j, by_j = _subset(self.pairs[h - 1], keep[self.pairs[h - 1][1]])
            self.pairs[h - 1] = i, renumbered[j], by_j
        if h < len(self.pairs):     # and the i side of relay h
            i, j, by_j = _subset(self.pairs[h], keep[self.pairs[h][0]])
            self.pairs[h] = renumbered[i], j, by_j
