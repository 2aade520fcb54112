"""Free convex regions grown around a chain's hops: the verifier's geometry, one hop at a time.

A corridor region holds a hop only where the decomposition happened to cut space; a hop the
verifier accepts may run through several regions. For a hop from p to q this builds a convex
polytope that holds the segment and no point of a building part grown by the clearance:

- a trust box: the segment's bounding box grown by ``margin_m`` on every side (given to the NLP
  as bounds on the relays: each relay ends two hops and stays in both boxes);
- for each part whose grown bounding box meets the trust box, the plane that separates it
  best from the segment (the largest gap among the separating-axis candidates: the part's face
  normals, its edge directions crossed with the segment's, and the directions from the
  segment's ends to the part's vertices), moved onto the grown part, so that the building
  lies wholly beyond it. Parts nearest first; a part already wholly beyond an accepted plane
  needs none of its own.

With both ends of the hop in its polytope, the whole segment is in it (convexity), hence
clear of every part: the refinement NLP can then move the ends anywhere inside, and a new
polytope around the moved hop lets it go further.

A plane that holds both ends cannot let a hop turn about the corner it touches (the turn takes
one end across the plane), so a box part nearer than ``pivot_within_m`` gets rows that let it
turn instead, by the box's feature nearest the hop:

- an edge (well inside its normal cone): an edge row, the NLP's bilinear row (seen along the
  edge, the hop's line passes the padded box's edge on the free side), exact while the edge
  stays the nearest feature;
- a face: the hop held beyond the face's plane at both ends of its run over the face, by a
  pivot row at an end of the hop and by an edge row where the run crosses the face's edge (a
  row at a fixed parameter there would slip as the hop slides along the face);
- else (a hop along an edge, or inside the pad): pivot rows, the hop's point nearest the box
  (at its parameter s; both ends of the stretch that runs within ``_STRETCH_TOL_M`` of it)
  beyond the box's supporting plane normal to the line between them, the signed distance
  linearised at the segment: exact to first order only.

The caller verifies the chain these rows give and shortens the relays' steps where a hop then
cuts a corner. On 20 fresh maps (seed 53 of ``studies.bench_verifier_gain``, where
``_EDGE_CONE`` was set) the edge and face rows cut the rounds that cut a corner from 42 of 95
(pivot rows alone) to 1 of 53. Parts are grown by the clearance plus ``SOLVER_PAD_M``, as the
corridors are, so the NLP's tolerances keep line of sight.

A hop that needs more than ``max_planes`` planes has its trust box shrunk until the parts
left without a plane fall outside it; where that cannot be done (a part without a plane
meets the hop's own bounding box) the hop keeps its corridor region, and ``fallback`` says
so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..scene._scenario import Scenario
from ._corridors import SOLVER_PAD_M
from ._grown_parts import GrownParts, grown_parts_near
from ._segment_box import near_stretch, nearest_on_segments

__all__ = ["HopRegions", "hop_regions"]

_SHRINK = 0.99          # a shrunk trust box stops this share of the way to the nearest part left out
_AXIS_EPS = 1e-9
# A hop's points within this much of its nearest distance to a box count as its contact stretch;
# a stretch longer than _STRETCH_SHARE of the hop is held beyond the box at both its ends.
_STRETCH_TOL_M = 0.02
_STRETCH_SHARE = 1e-3
# The pivot row's normal is taken against the box grown by half a pad less than the clearance:
# every hop the verifier accepts (the pad's margin may be spent by a pivot's linearisation) is
# at least that far from it, so the direction to it is well defined.
_NORMAL_INSET_M = 1.5 * SOLVER_PAD_M
# cos of the smallest angle between a hop and a box edge for an edge row (nearer parallel: a face's contact)
_EDGE_PARALLEL = 0.98
# a face's run crossing an edge gets an edge row there where the hop's length across the edge is this share at least
_ACROSS_LEAST = 0.02
# sin of the smallest angle between the direction from an edge to the hop and either face at the edge
_EDGE_CONE = 0.03


def _best_planes(p: np.ndarray, q: np.ndarray, parts: GrownParts, which: np.ndarray):
    """For segments p -> q (T, 3) and parts ``which`` (T,): the separating plane with the
    largest gap. Returns unit rows a (T, 3) pointing at the part, b (T,) with the part in
    ``a . x >= b`` (the plane touches it), and the gap (T,) from the segment to the plane."""
    verts, normals, edges = parts.verts[which], parts.normals[which], parts.edges[which]
    d = q - p
    ends = np.stack([p, q], axis=1)                                     # (T, 2, 3)
    axes = np.concatenate([normals, np.cross(edges, d[:, None, :]),
                           (verts[:, None] - ends[:, :, None]).reshape(len(p), -1, 3)], axis=1)
    length = np.linalg.norm(axes, axis=2)
    ok = length > _AXIS_EPS
    axes = axes / np.where(ok, length, 1.0)[..., None]
    seg = np.einsum("tqd,tad->tqa", ends, axes)                          # (T, 2, A)
    part = np.einsum("tvd,tad->tva", verts, axes)                        # (T, V, A)
    beyond_plus = part.min(axis=1) - seg.max(axis=1)                     # the part on the +axis side
    beyond_minus = seg.min(axis=1) - part.max(axis=1)
    gap = np.where(ok, np.maximum(beyond_plus, beyond_minus), -np.inf)
    best = np.argmax(gap, axis=1)
    rows = np.arange(len(p))
    plus = beyond_plus[rows, best] >= beyond_minus[rows, best]
    a = np.where(plus[:, None], 1.0, -1.0) * axes[rows, best]
    b = np.where(plus, part.min(axis=1)[rows, best], -part.max(axis=1)[rows, best])
    return a, b, gap[rows, best]


def _outside(toward: np.ndarray) -> np.ndarray:
    """(T, 3): the coordinates in which a hop's nearest point lies beyond its box (``toward``,
    from the inset box to the point), by at least ``_EDGE_CONE`` of the distance: one for a
    face, two for an edge. A direction within that of a face counts as the face's: a turn of a
    step could take the edge's row, held, into the box about the edge."""
    return np.abs(toward) >= _EDGE_CONE * np.linalg.norm(toward, axis=1)[:, None]


def _edge_rows(p, q, nearest, toward, lo, hi):
    """Which hops p -> q (T, 3) pass their box [lo, hi] (the padded box) nearest at an edge
    (``toward``, from the inset box to the hop's nearest point ``nearest``, leaves exactly two
    coordinates), and for those an edge row: the padded box's edge point beside the nearest
    point, and the edge's direction signed so that ((q - p) x (c - p)) . d >= 0 keeps the hop's
    line on the free side, over the hop's length across the edge (so that the row reads in
    metres). A hop nearly along the edge (cosine above ``_EDGE_PARALLEL``) gets none: seen
    along the edge it is nearly a point, and its contact is a face's."""
    out = _outside(toward)
    axis = np.argmin(out, axis=1)                       # the edge's direction: the one coordinate left
    u = q - p
    along = np.abs(u[np.arange(len(u)), axis]) / np.maximum(np.linalg.norm(u, axis=1), 1e-300)
    edge = (out.sum(axis=1) == 2) & (along < _EDGE_PARALLEL)
    corner = np.where(out, np.where(toward > 0, hi, lo), nearest)
    d, _ = _edge_direction(p, u, axis, lo, hi)
    return edge & np.any(d != 0, axis=1), corner, d


def _edge_direction(p, u, axis, lo, hi):
    """For hops p + s u (T, 3) and box edges along ``axis`` (T,) of boxes [lo, hi]: the edge row's
    direction (T, 3), the axis signed toward the box's side of the hop's line and divided by the
    hop's length across the edge (so that the row reads as the line's distance from the edge, in
    metres; zero where the box's centre lies on the line), and that length (T,)."""
    d = np.zeros_like(u)
    d[np.arange(len(u)), axis] = 1.0
    side = np.sign(np.einsum("td,td->t", np.cross(u, (lo + hi) / 2.0 - p), d))
    across = np.linalg.norm(np.cross(u, d), axis=1)
    return d * (side / np.maximum(across, 1e-300))[:, None], across


def _over_face(p, q, toward, lo, hi):
    """Which hops p -> q (T, 3) pass their box [lo, hi] (the padded box) nearest at a face
    (``toward`` leaves one coordinate), and for those the hop's parameters (s_lo, s_hi) (T,)
    where it runs over the face (its other two coordinates within the face's): held beyond the
    face's plane at both, the hop is beyond it all the way over the face (its distance to the
    plane is linear in s). Where an end is the hop's crossing of an edge of the face (not an end
    of the hop), a row at that s would not hold as the hop slides along the face; an edge row at
    that edge does (``ends_edge`` (T, 2), the rows' points and signed directions (T, 2, 3)),
    unless the hop's length across that edge is under ``_ACROSS_LEAST`` of its length."""
    out = _outside(toward)
    face = out.sum(axis=1) == 1
    u = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (lo - p) / u, (hi - p) / u
    enter, leave = np.minimum(a, b), np.maximum(a, b)
    inside = (p >= lo) & (p <= hi)                         # a coordinate that does not change
    enter = np.where(out | (u == 0), np.where(out | inside, -np.inf, np.inf), enter)
    leave = np.where(out | (u == 0), np.where(out | inside, np.inf, -np.inf), leave)
    rows = np.arange(len(p))
    ends = np.stack([enter.max(axis=1), leave.min(axis=1)], axis=1)            # (T, 2)
    crossed = np.stack([enter.argmax(axis=1), leave.argmin(axis=1)], axis=1)   # the axis of each crossing
    normal_axis = np.argmax(out, axis=1)
    at_edge = (ends > 0.0) & (ends < 1.0) & (crossed != normal_axis[:, None])
    ends = np.clip(ends, 0.0, 1.0)
    plane = np.where(toward[rows, normal_axis] > 0, hi[rows, normal_axis], lo[rows, normal_axis])
    corners = p[:, None] + ends[..., None] * u[:, None]                         # (T, 2, 3)
    corners[rows, :, normal_axis] = plane[:, None]
    axis = np.where(at_edge, 3 - normal_axis[:, None] - crossed, 0)            # the edge's direction
    d, across = (np.stack(x, axis=1) for x in zip(*(_edge_direction(p, u, axis[:, e], lo, hi) for e in (0, 1))))
    ends_edge = at_edge & np.any(d != 0, axis=2) & (across > _ACROSS_LEAST * np.linalg.norm(u, axis=1)[:, None])
    return face & (ends[:, 1] > ends[:, 0]), ends[:, 0], ends[:, 1], ends_edge, corners, d


@dataclass(frozen=True, eq=False)
class HopRegions:
    """Half-spaces ``A x <= b`` per hop (A (H, F, 3), b (H, F); unused rows ``0 . x <= 1``);
    pivot rows ``(1 - s) a . x_h + s a . x_{h+1} <= e`` per hop (``pivot_a`` (H, K, 3),
    ``pivot_e``, ``pivot_s`` (H, K); unused rows ``0 <= 1``); edge rows
    ``((x_{h+1} - x_h) x (c - x_h)) . d >= 0`` per hop (``edge_c``, ``edge_d`` (H, K, 3); unused
    rows zero); bounds on the relays from the trust boxes (``relay_lo``, ``relay_hi`` (N, 3),
    infinite where none applies); the hops that kept their corridor region (``fallback``, empty
    when none); planes, and pivot and edge rows, per hop."""

    A: np.ndarray
    b: np.ndarray
    pivot_a: np.ndarray
    pivot_e: np.ndarray
    pivot_s: np.ndarray
    edge_c: np.ndarray
    edge_d: np.ndarray
    relay_lo: np.ndarray
    relay_hi: np.ndarray
    fallback: tuple[int, ...]
    planes: np.ndarray
    pivots: np.ndarray

    @property
    def pivot_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The NLP's pivot and edge rows: (a, e, s, c, d)."""
        return self.pivot_a, self.pivot_e, self.pivot_s, self.edge_c, self.edge_d


def hop_regions(scenario: Scenario, chain: np.ndarray, *, margin_m: float, max_planes: int,
                max_pivots: int = 0, pivot_within_m: float = 0.0, no_pivots: np.ndarray | None = None) -> HopRegions:
    """A free convex polytope around every hop of ``chain`` (N+2, 3), and pivot rows for the
    box parts nearer than ``pivot_within_m`` (at most ``max_pivots`` a hop, nearest first; the
    rest get planes) except on the hops ``no_pivots`` ((H,) bool) marks; see the module
    docstring. Rows: at most ``max_planes`` separating planes a hop; the trust boxes become
    bounds on the relays (a relay ends two hops and stays in both boxes)."""
    p, q = chain[:-1], chain[1:]
    seg_lo, seg_hi = np.minimum(p, q), np.maximum(p, q)
    parts = grown_parts_near(scenario, scenario.clearance_m + SOLVER_PAD_M, seg_lo - margin_m, seg_hi + margin_m)
    H, F = len(p), max_planes
    A = np.zeros((H, F, 3))
    b = np.ones((H, F))
    K = max_pivots
    pivot_a, pivot_e, pivot_s = np.zeros((H, K, 3)), np.ones((H, K)), np.zeros((H, K))
    edge_c, edge_d = np.zeros((H, K, 3)), np.zeros((H, K, 3))
    pivots = np.zeros(H, dtype=np.int64)
    # The separation of each part's box from each hop's box (the largest per-axis gap; <= 0: they meet).
    sep = np.max(np.maximum(parts.lo[None] - seg_hi[:, None], seg_lo[:, None] - parts.hi[None]), axis=2) \
        if parts.n else np.zeros((H, 0))
    hop_idx, part_idx = np.nonzero(sep < margin_m)
    if len(hop_idx):
        a_all, b_all, gap_all = _best_planes(p[hop_idx], q[hop_idx], parts, part_idx)
        pivoting = np.zeros(len(hop_idx), dtype=bool)
        s_all, s_lo, s_hi = np.zeros(len(hop_idx)), np.zeros(len(hop_idx)), np.zeros(len(hop_idx))
        normal, support = np.zeros((len(hop_idx), 3)), np.zeros(len(hop_idx))
        edge, face = np.zeros(len(hop_idx), dtype=bool), np.zeros(len(hop_idx), dtype=bool)
        ends_edge = np.zeros((len(hop_idx), 2), dtype=bool)
        ends_c, ends_d = np.zeros((len(hop_idx), 2, 3)), np.zeros((len(hop_idx), 2, 3))
        corner, direction = np.zeros((len(hop_idx), 3)), np.zeros((len(hop_idx), 3))
        inset = _NORMAL_INSET_M
        # Only box parts whose bounding box is near enough can pivot (the boxes' separation is at
        # most the distance): the nearest points are sought for those alone.
        near = np.flatnonzero(parts.box[part_idx] & (sep[hop_idx, part_idx] < pivot_within_m + inset)) if K else []
        if len(near):
            hp, pp = p[hop_idx[near]], q[hop_idx[near]]
            lo_in, hi_in = parts.lo[part_idx[near]] + inset, parts.hi[part_idx[near]] - inset
            s_all[near], nearest = nearest_on_segments(hp, pp, lo_in, hi_in)
            toward = nearest - np.clip(nearest, lo_in, hi_in)               # from the box to the hop
            dist = np.linalg.norm(toward, axis=1)
            s_lo[near], s_hi[near] = near_stretch(hp, pp, lo_in, hi_in, s_all[near], dist, _STRETCH_TOL_M)
            pivoting[near] = (dist - inset < pivot_within_m) & (dist > 0.25 * SOLVER_PAD_M)
            # The normal at the hop's point nearest the box, for every row of the box: at both ends
            # of a stretch too (a normal of its own at an end that lies past the face's edge would
            # let the stretch between the two points cut the corner; measured worse, docs/decisions.md).
            normal[near] = toward / np.maximum(dist, 1e-300)[:, None]
            lo_p, hi_p = parts.lo[part_idx[near]], parts.hi[part_idx[near]]
            support[near] = (np.einsum("td,td->t", normal[near], (hi_p + lo_p) / 2.0)
                             + np.einsum("td,td->t", np.abs(normal[near]), (hi_p - lo_p) / 2.0))   # padded box
            edge[near], corner[near], direction[near] = _edge_rows(hp, pp, nearest, toward, lo_p, hi_p)
            face[near], over_lo, over_hi, ends_edge[near], ends_c[near], ends_d[near] = \
                _over_face(hp, pp, toward, lo_p, hi_p)
            s_lo[near] = np.where(face[near], over_lo, s_lo[near])
            s_hi[near] = np.where(face[near], over_hi, s_hi[near])
            # a face's rows hold the hop beyond the face's own plane
            on_face = near[face[near]]
            if len(on_face):
                axis_n = np.argmax(_outside(toward[face[near]]), axis=1)
                sign = np.sign(toward[face[near]][np.arange(len(on_face)), axis_n])
                normal[on_face] = 0.0
                normal[on_face, axis_n] = sign
                lo_f, hi_f = parts.lo[part_idx[on_face]], parts.hi[part_idx[on_face]]
                support[on_face] = np.where(sign > 0, hi_f[np.arange(len(on_face)), axis_n],
                                            -lo_f[np.arange(len(on_face)), axis_n])
    fallback, planes = [], np.zeros(H, dtype=np.int64)
    box_lo, box_hi = np.full((H, 3), -np.inf), np.full((H, 3), np.inf)
    for h in range(H):
        mine = np.flatnonzero(hop_idx == h)
        mine = mine[np.argsort(gap_all[mine], kind="stable")] if len(mine) else mine
        near, rows, edge_rows = [], 0, 0
        for k in mine if no_pivots is None or not no_pivots[h] else ():
            if not pivoting[k]:
                continue
            if edge[k]:                                 # exact: the line passes the edge on the free side
                if edge_rows == K:
                    continue
                edge_c[h, edge_rows], edge_d[h, edge_rows] = corner[k], direction[k]
                edge_rows += 1
                near.append(k)
                continue
            at = (s_lo[k], s_hi[k]) if s_hi[k] - s_lo[k] > _STRETCH_SHARE else (s_all[k],)
            by_edge = ends_edge[k] if face[k] and len(at) == 2 else np.zeros(len(at), dtype=bool)
            if rows + int(np.sum(~by_edge)) > K or edge_rows + int(np.sum(by_edge)) > K:
                continue
            for end, s_k in enumerate(at):              # -n . x(s) <= -support: the point stays beyond
                if by_edge[end]:                        # ... or the line passes the face's edge there
                    edge_c[h, edge_rows], edge_d[h, edge_rows] = ends_c[k, end], ends_d[k, end]
                    edge_rows += 1
                    continue
                pivot_a[h, rows], pivot_e[h, rows], pivot_s[h, rows] = -normal[k], -support[k], s_k
                rows += 1
            near.append(k)
        pivots[h] = rows + edge_rows
        rows_a, rows_b, left_out = [], [], []
        for k in mine:
            if k in near:
                continue
            v = parts.verts[part_idx[k]]
            if rows_a and np.any(np.all(np.stack(rows_a) @ v.T >= np.array(rows_b)[:, None] - 1e-12, axis=1)):
                continue                                 # wholly beyond a plane already accepted
            if len(rows_a) == max_planes:
                left_out.append(sep[h, part_idx[k]])
                continue
            gap = gap_all[k]
            # Never closer than the hop is now (a hop inside the solver pad keeps its ends valid).
            offset = b_all[k] if gap >= 0 else max(b_all[k], float(np.max(chain[h:h + 2] @ a_all[k])))
            rows_a.append(a_all[k])
            rows_b.append(offset)
        margin = margin_m
        if left_out:
            nearest = min(left_out)
            if nearest <= 0:
                fallback.append(h)
                continue
            margin = min(margin_m, _SHRINK * nearest)
        n_planes = len(rows_a)
        box_lo[h], box_hi[h] = seg_lo[h] - margin, seg_hi[h] + margin
        if n_planes:
            A[h, :n_planes] = np.stack(rows_a)
            b[h, :n_planes] = rows_b
        planes[h] = n_planes
    relay_lo, relay_hi = np.maximum(box_lo[:-1], box_lo[1:]), np.minimum(box_hi[:-1], box_hi[1:])
    return HopRegions(A, b, pivot_a, pivot_e, pivot_s, edge_c, edge_d, relay_lo, relay_hi,
                      tuple(fallback), planes, pivots)
