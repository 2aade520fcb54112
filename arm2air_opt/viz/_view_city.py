"""The buildings of the browser view as meshes, drawn so that a big city stays a small file.

Up to ``NAMED_MAX`` buildings, each is its own mesh, named in the scene tree (``/city/b012
...``), with dark outlines. A bigger city is split by the chains' reach: the horizontal box
around the ellipse of the points that N+1 hops of ``r_max`` can visit from the gateway to the
target, grown to hold every chain drawn and by ``r_max`` more. Buildings that meet it are drawn
in full with outlines (named one by one while they are at most ``NAMED_MAX``, else merged);
those beyond are drawn as their bounding boxes without outlines. Merged buildings share one
mesh per band of grey (``_SHADES``), and a merged mesh shares its vertices (the material is
flat-shaded): a few large objects instead of one per building, which is what the file and
the browser pay for. Measured (21,296 tiled Delft buildings): docs/decisions.md.
"""

from __future__ import annotations

import numpy as np

from ..scene._scenario import Scenario
from ._plotting import _faces

__all__ = ["NAMED_MAX", "box_shells", "draw_buildings", "face_shells", "near_reach", "shade_bands"]

NAMED_MAX = 1_000
_SHADES = 8
_GREYS = (0.30, 0.70)  # the Greys colormap range: lowest to tallest building


def draw_buildings(scene, chains: list[np.ndarray]) -> None:
    """The buildings of ``scene`` (the view's ``_Scene``: its Meshcat, ``_mesh``, ``_outlines``)
    for the chains drawn (each (N+2, 3)), as the module docstring says."""
    from matplotlib import colormaps

    scn, ws = scene.scn, scene.scn.workspace
    tops = np.array([float(b.aabb[1][2]) for b in scn.buildings])
    lo = float(ws.min[2])
    hi = max(float(tops.max()) if len(tops) else float(ws.max[2]), lo + 1.0)
    greys = colormaps["Greys"]

    def grey(shade):
        return scene._rgba(greys(_GREYS[0] + (_GREYS[1] - _GREYS[0]) * shade)[:3])

    near = np.ones(len(tops), dtype=bool) if len(tops) <= NAMED_MAX else near_reach(scn, chains)
    idx = np.flatnonzero(near)
    band, shades = shade_bands(tops, lo, hi)
    faces = []
    if len(idx) <= NAMED_MAX:
        for i in idx:
            bld = scn.buildings[i]
            verts, tris, fs = face_shells([bld])
            faces += fs
            name = f"b{i:03d}" + (f" {bld.name}" if bld.name and bld.name != f"b{i}" else "")
            parts = f", {len(bld.parts)} parts" if len(bld.parts) > 1 else ""
            scene._mesh(f"/city/{_seg(name)} (top {tops[i]:.1f} m{parts})", verts, tris,
                        grey((tops[i] - lo) / (hi - lo)))
    else:
        for k, shade in enumerate(shades):
            members = idx[band[idx] == k]
            verts, tris, fs = face_shells([scn.buildings[i] for i in members])
            faces += fs
            scene._mesh(f"/city/within reach (merged)/{len(members)} buildings, shade {k}", verts, tris, grey(shade))
    scene._outlines(faces)
    far = np.flatnonzero(~near)
    if len(far):
        obs = scn.obstacles  # each building's bounding box, from its parts'
        box_lo = np.full((len(tops), 3), np.inf)
        box_hi = np.full((len(tops), 3), -np.inf)
        np.minimum.at(box_lo, obs.building_of_part, obs.aabb_min)
        np.maximum.at(box_hi, obs.building_of_part, obs.aabb_max)
        for k, shade in enumerate(shades):
            sel = far[band[far] == k]
            verts, tris = box_shells(box_lo[sel], box_hi[sel])
            scene._mesh(f"/city/beyond reach (boxes)/{len(sel)} buildings, shade {k}", verts, tris, grey(shade))


def _seg(text: str) -> str:
    """A name usable as one Meshcat path segment ("/" separates segments)."""
    return " ".join(str(text).replace("/", "|").split())


def near_reach(scn: Scenario, chains: list[np.ndarray]) -> np.ndarray:
    """(B,) True for the buildings whose bounding box meets the chains' reach (module docstring)."""
    g, t = scn.gateway[:2], scn.target[:2]
    d = t - g
    c = float(np.linalg.norm(d)) / 2
    a = max(scn.n_hops * scn.r_max / 2, c)  # a chain longer than the ellipse's axis cannot exist
    b = np.sqrt(max(a * a - c * c, 0.0))
    u = d / (2 * c) if c > 0 else np.array([1.0, 0.0])
    half = np.array([np.hypot(a * u[0], b * u[1]), np.hypot(a * u[1], b * u[0])])
    lo, hi = (g + t) / 2 - half, (g + t) / 2 + half
    for chain in chains:
        lo, hi = np.minimum(lo, chain[:, :2].min(axis=0)), np.maximum(hi, chain[:, :2].max(axis=0))
    lo, hi = lo - scn.r_max, hi + scn.r_max
    obs = scn.obstacles
    owner = obs.building_of_part
    b_lo = np.full((len(scn.buildings), 2), np.inf)
    b_hi = np.full((len(scn.buildings), 2), -np.inf)
    np.minimum.at(b_lo, owner, obs.aabb_min[:, :2])
    np.maximum.at(b_hi, owner, obs.aabb_max[:, :2])
    return np.all(b_lo <= hi, axis=1) & np.all(b_hi >= lo, axis=1)


def shade_bands(tops: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Each building's band (B,) and each band's shade in [0, 1] (``_SHADES``,): taller is darker."""
    frac = np.clip((tops - lo) / (hi - lo), 0.0, 1.0)
    band = np.minimum((frac * _SHADES).astype(int), _SHADES - 1)
    return band, (np.arange(_SHADES) + 0.5) / _SHADES


def box_shells(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of K boxes [lo, hi] ((K, 3) each) without their bottoms: vertices (8K, 3) and
    outward triangles (10K, 3), the 8 corners of each box shared by its faces."""
    k = len(lo)
    bits = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=float)  # corner i: x, y, z bits
    verts = (lo[:, None, :] + bits[None] * (hi - lo)[:, None, :]).reshape(-1, 3)
    quads = [(4, 5, 7, 6), (0, 1, 5, 4), (1, 3, 7, 5), (3, 2, 6, 7), (2, 0, 4, 6)]  # top, -y, +x, +y, -x
    tri = np.array([t for q in quads for t in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])
    tris = (tri[None] + 8 * np.arange(k)[:, None, None]).reshape(-1, 3)
    return verts, tris.astype(np.int32)


def face_shells(buildings) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """One mesh of the buildings' parts, each face a fan of triangles (the bottoms left out):
    vertices (V, 3), triangles (T, 3), and the faces themselves (for the outlines)."""
    verts, tris, faces, base = [], [], [], 0
    for bld in buildings:
        for part in bld.parts:
            for face in _faces(part):
                n = len(face)
                fan = np.stack([np.zeros(n - 2, dtype=int), np.arange(1, n - 1), np.arange(2, n)], axis=1)
                verts.append(face)
                tris.append(fan + base)
                faces.append(face)
                base += n
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32), []
    return np.vstack(verts), np.vstack(tris).astype(np.int32), faces
