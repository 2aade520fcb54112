"""IMPC-MD's per-link line-of-sight regions: for each link and MPC step, one separating plane
per nearby building part (a vectorised separating-axis test over every part), pulled back by
bisection where the link's segments cross, and the shared range ball of the link's two ends."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import arm2air_opt as ao

from ._impc_mpc import MPCSettings

__all__ = ["BuildingParts", "link_regions", "shared_ball"]

_BISECT_ROUNDS = 8


@dataclass(frozen=True, eq=False)
class BuildingParts:
    """Every convex building part of a scenario, padded for vectorised separating-axis tests."""

    verts: np.ndarray       # (P, V, 3), padded by repeating the first vertex
    normals: np.ndarray     # (P, F, 3), padded with zeros
    edges: np.ndarray       # (P, E, 3) edge directions, padded with zeros
    lo: np.ndarray          # (P, 3) bounding boxes
    hi: np.ndarray

    @classmethod
    def of(cls, scenario: ao.Scenario) -> "BuildingParts":
        parts = [p for b in scenario.buildings for p in b.parts]
        verts, normals, edges = [], [], []
        for part in parts:
            verts.append(np.asarray(part.vertices, dtype=float))
            normals.append(part.halfspaces[0])
            if isinstance(part, ao.Box):
                edges.append(np.eye(3))
            else:
                tri = part.triangles
                e = np.concatenate([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]])
                e /= np.linalg.norm(e, axis=1, keepdims=True)
                e = e * np.where(e[:, :1] < 0, -1.0, 1.0)         # one sign per direction
                edges.append(np.unique(np.round(e, 9), axis=0))
        n = len(parts)

        def pad(rows, fill_first: bool) -> np.ndarray:
            width = max((len(r) for r in rows), default=1)
            out = np.zeros((n, width, 3))
            for i, r in enumerate(rows):
                out[i, :len(r)] = r
                if fill_first and len(r) < width:
                    out[i, len(r):] = r[0]
            return out

        v = pad(verts, True)
        return cls(v, pad(normals, False), pad(edges, False),
                   v.min(axis=1) if n else np.zeros((0, 3)), v.max(axis=1) if n else np.zeros((0, 3)))

    @property
    def n(self) -> int:
        return len(self.verts)


def _best_planes(points: np.ndarray, parts: BuildingParts, which: np.ndarray, clearance: float):
    """For each set of points (T, Q, 3) and building part ``which`` (T,), the plane that
    separates them best among the separating-axis candidates. Returns rows a (T, 3) (unit,
    pointing at the building) and b (T,) with the points on ``a . x <= b`` and the building
    beyond, plus the gap (T,) between them along a (<= 0: they meet)."""
    verts, normals, edges = parts.verts[which], parts.normals[which], parts.edges[which]
    T, Q = points.shape[:2]
    iu, ju = np.triu_indices(Q, 1)
    pe = points[:, ju] - points[:, iu]                                    # (T, Q(Q-1)/2, 3)
    cross_pe = np.cross(edges[:, :, None, :], pe[:, None, :, :]).reshape(T, -1, 3)
    ia, ja = np.triu_indices(pe.shape[1], 1)
    cross_pp = np.cross(pe[:, ia], pe[:, ja])
    point_vertex = (verts[:, None, :, :] - points[:, :, None, :]).reshape(T, -1, 3)
    axes = np.concatenate([normals, cross_pe, cross_pp, point_vertex], axis=1)   # (T, A, 3)
    length = np.linalg.norm(axes, axis=2)
    ok = length > 1e-9
    axes = axes / np.where(ok, length, 1.0)[..., None]
    proj_p = np.einsum("tqd,tad->tqa", points, axes)
    proj_v = np.einsum("tvd,tad->tva", verts, axes)
    gap_plus = proj_p.min(axis=1) - proj_v.max(axis=1)                   # points beyond +axis
    gap_minus = proj_v.min(axis=1) - proj_p.max(axis=1)                  # points beyond -axis
    gap = np.where(ok, np.maximum(gap_plus, gap_minus), -np.inf)
    best = np.argmax(gap, axis=1)
    rows = np.arange(T)
    u = axes[rows, best]
    plus = gap_plus[rows, best] >= gap_minus[rows, best]
    g = gap[rows, best]
    offset = np.where(g > 0, np.minimum(clearance, g), clearance)     # never closer than now, inside the clearance
    a = np.where(plus[:, None], -u, u)
    b = np.where(plus, -proj_v.max(axis=1)[rows, best], proj_v.min(axis=1)[rows, best]) - offset
    return a, b, g


def link_regions(now_i, next_i, now_j, next_j, origin, parts: BuildingParts, settings: MPCSettings, clearance: float):
    """The region rows of one link at every horizon step: ``now_*``, ``next_*`` (K, 3) are
    the two ends' previous predictions at steps k and k+1, ``origin`` (2, 3) their positions
    now. Returns a (K, F, 3) and b (K, F) (unused rows 0 . x <= 1) and how many planes did
    not fit.

    At each step, one plane per building within the horizon's reach separates it from both
    ends' points at steps k and k+1 (``_best_planes``); where they meet it, the step k+1 points
    are pulled back toward step k by bisection (``_BISECT_ROUNDS``), as the authors do.
    Buildings are taken nearest first and skipped when an accepted plane already puts them
    wholly beyond; at most F planes per step."""
    K, F = settings.horizon, settings.max_planes
    a_out = np.zeros((K, F, 3))
    b_out = np.ones((K, F))
    if parts.n == 0:
        return a_out, b_out, 0
    grow = settings.reach_m + clearance + 1e-6
    box_lo, box_hi = origin.min(axis=0) - grow, origin.max(axis=0) + grow
    cand = np.flatnonzero(np.all((parts.lo <= box_hi) & (parts.hi >= box_lo), axis=1))
    if len(cand) == 0:
        return a_out, b_out, 0
    C = len(cand)
    which = np.tile(cand, K)                                             # (K*C,) step-major
    now = np.stack([now_i, now_j], axis=1)                               # (K, 2, 3)
    nxt = np.stack([next_i, next_j], axis=1)
    now_t = np.repeat(now, C, axis=0)
    nxt_t = np.repeat(nxt, C, axis=0)
    a, b, gap = _best_planes(np.concatenate([now_t, nxt_t], axis=1), parts, which, clearance)
    short = gap < clearance
    if short.any():                                                     # pull step k+1 back (bisection)
        idx = np.flatnonzero(short)
        lo_t, hi_t = np.zeros(len(idx)), np.ones(len(idx))
        for _ in range(_BISECT_ROUNDS):
            mid = (lo_t + hi_t) / 2.0
            pts = np.concatenate([now_t[idx], now_t[idx] + mid[:, None, None] * (nxt_t[idx] - now_t[idx])], axis=1)
            _, _, gm = _best_planes(pts, parts, which[idx], clearance)
            good = gm >= clearance
            lo_t = np.where(good, mid, lo_t)
            hi_t = np.where(good, hi_t, mid)
        pts = np.concatenate([now_t[idx], now_t[idx] + lo_t[:, None, None] * (nxt_t[idx] - now_t[idx])], axis=1)
        a[idx], b[idx], gap[idx] = _best_planes(pts, parts, which[idx], clearance)
    a = a.reshape(K, C, 3)
    b = b.reshape(K, C)
    # nearest first; a building already wholly beyond an accepted plane needs none of its own
    centre = now.mean(axis=1)                                            # (K, 3)
    lo_c, hi_c = parts.lo[cand], parts.hi[cand]
    dist = np.linalg.norm(np.maximum(np.maximum(lo_c[None] - centre[:, None], centre[:, None] - hi_c[None]), 0.0),
                          axis=2)                                        # (K, C)
    order = np.argsort(dist, axis=1)
    verts = parts.verts[cand]                                            # (C, V, 3)
    count = np.zeros(K, dtype=int)
    dropped = 0
    ks = np.arange(K)
    for rank in range(C):
        c = order[:, rank]                                               # (K,) the next building per step
        if rank:
            # is building c wholly beyond one of the planes accepted so far?
            used = np.arange(F)[None, :] < count[:, None]                # (K, F)
            side = np.einsum("kfd,kvd->kfv", a_out, verts[c]) - b_out[:, :, None]   # (K, F, V)
            beyond = np.any(used & np.all(side > 0, axis=2), axis=1)
        else:
            beyond = np.zeros(K, dtype=bool)
        take = ~beyond & (count < F)
        dropped += int(np.sum(~beyond & (count >= F)))
        kk = ks[take]
        a_out[kk, count[kk]] = a[kk, c[kk]]
        b_out[kk, count[kk]] = b[kk, c[kk]]
        count[kk] += 1
    return a_out, b_out, dropped


def shared_ball(p_i, p_i_next, p_j, p_j_next, radius):
    """The authors' ``get_circle``: the centres (K, 3) of balls of ``radius`` holding both
    ends' step-k points, moved from their midpoint toward the mean of the step k and k+1
    points as far as keeps both within 0.95 of the radius."""
    warn = 0.95 * radius
    mid = (p_i + p_j) / 2.0
    mean4 = (p_i + p_i_next + p_j + p_j_next) / 4.0
    far = np.linalg.norm(p_i - p_j, axis=1) > 2.0 * warn

    def inside(c):
        return (np.linalg.norm(c - p_i, axis=1) < warn) & (np.linalg.norm(c - p_j, axis=1) < warn)

    lo_t, hi_t = np.zeros(len(mid)), np.ones(len(mid))
    for _ in range(_BISECT_ROUNDS):
        t = (lo_t + hi_t) / 2.0
        ok = inside(mid + t[:, None] * (mean4 - mid))
        lo_t = np.where(ok, t, lo_t)
        hi_t = np.where(ok, hi_t, t)
    centre = np.where(inside(mean4)[:, None], mean4, mid + lo_t[:, None] * (mean4 - mid))
    return np.where(far[:, None], mid, centre)


# --------------------------------------------------------------------------------------
# Staging and the run
