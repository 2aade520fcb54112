"""The compact scenario file (``.npz``, numpy's zip of arrays, read without pickle): the same
scenario as the readable JSON, for cities of thousands of buildings.

Arrays::

    format         "arm2air-scenario-npz/1"
    header         the readable JSON form without its "buildings" (one string)
    names          (B,) building names
    part_building  (P,) each part's building: 0, 1, ... in order, every building one part or more
    part_kind      (P,) 0 a box, 1 a convex polytope
    vertex_start   (P+1,) where each part's rows begin in ``vertices``
    vertices       (V, 3) a box's rows min and max; a polytope's hull vertices
    plane_start    (P+1,) where each part's facet planes begin in ``planes`` (a box has none)
    planes         (F, 4) rows [a_x, a_y, a_z, b] of a polytope's facets a . x <= b
    tri_start      (P+1,) where each part's surface triangles begin in ``triangles``
    triangles      (T, 3) a polytope's outward surface triangles, as indices of its own vertex rows

Why it is fast: the readable file builds every polytope with qhull, a Python call per part
(about 0.1 ms each, most of its load time). Here each polytope's facet planes come with its
vertices and are checked against them for all parts at once: every vertex inside every plane,
every plane through at least 3 vertices, every vertex on at least 3 planes, and Euler's
V - E + F = 2 with E half the planes' vertex counts, which fails when a facet is missing or
repeated. A polytope whose planes fail the check is rebuilt from its vertices by qhull, as
the readable file is: the vertices define it, the planes only spare the computation.

The surface triangles (what the obstacle point cloud and the figures draw) spare the hull the
same way, where they check out too: 2V - 4 of them, each on one of the part's facet planes and
facing out, and each directed edge once with its reverse, a closed surface that covers the
hull's boundary once. Otherwise ``triangles`` is computed by qhull when first asked for.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from .._errors import ScenarioError, within
from ._geometry import Box, Building, ConvexPolytope
from ._scenario import MAX_BUILDINGS, MAX_LENGTH_M, Scenario

__all__ = ["FORMAT", "is_packed", "load_packed", "save_packed"]

FORMAT = "arm2air-scenario-npz/1"
_ARRAYS = {  # name: (dtype kinds, number of dimensions, columns)
    "format": ("U", 0, None), "header": ("U", 0, None), "names": ("U", 1, None),
    "part_building": ("iu", 1, None), "part_kind": ("iu", 1, None), "vertex_start": ("iu", 1, None),
    "vertices": ("f", 2, 3), "plane_start": ("iu", 1, None), "planes": ("f", 2, 4),
    "tri_start": ("iu", 1, None), "triangles": ("iu", 2, 3),
}
_ON_PLANE_RTOL = 1e-8  # a vertex on a plane: within this times (1 + its part's largest |coordinate|)
_PAIRS_PER_CHUNK = 2_000_000  # (vertex, plane) pairs checked at once: temporaries of ~100 MB


def is_packed(path) -> bool:
    """Is the file a zip archive (the compact form), whatever its name?"""
    try:
        with open(path, "rb") as f:
            return f.read(4) == b"PK\x03\x04"
    except OSError:
        return False  # the JSON reader says why, naming the file


def save_packed(scn: Scenario, path) -> Path:
    from ._scenario_io import scenario_to_dict

    header = scenario_to_dict(scn)
    del header["buildings"]
    parts = [(i, p) for i, bld in enumerate(scn.buildings) for p in bld.parts]
    rows = [np.stack([p.min, p.max]) if isinstance(p, Box) else p.vertices for _, p in parts]
    planes = [np.hstack([p.halfspaces[0], p.halfspaces[1][:, None]]) for _, p in parts
              if isinstance(p, ConvexPolytope)]
    n_planes = [len(p.halfspaces[1]) if isinstance(p, ConvexPolytope) else 0 for _, p in parts]
    tris = [_local_triangles(p) for _, p in parts]
    arrays = {
        "format": np.array(FORMAT), "header": np.array(json.dumps(header)),
        "names": np.array([b.name for b in scn.buildings], dtype=str),
        "part_building": np.array([i for i, _ in parts], dtype=np.int64),
        "part_kind": np.array([isinstance(p, ConvexPolytope) for _, p in parts], dtype=np.int8),
        "vertex_start": np.concatenate([[0], np.cumsum([len(r) for r in rows])]).astype(np.int64),
        "vertices": np.vstack(rows) if rows else np.zeros((0, 3)),
        "plane_start": np.concatenate([[0], np.cumsum(n_planes)]).astype(np.int64),
        "planes": np.vstack(planes) if planes else np.zeros((0, 4)),
        "tri_start": np.concatenate([[0], np.cumsum([len(t) for t in tris])]).astype(np.int64),
        "triangles": np.vstack(tris).astype(np.int32) if tris else np.zeros((0, 3), np.int32),
    }
    path = Path(path)
    with open(path, "wb") as f:  # a file object: np.savez would append ".npz" to a bare name
        np.savez(f, **arrays)
    return path


def _local_triangles(part) -> np.ndarray:
    """A polytope's surface triangles as indices of its vertex rows ((T, 3); none for a box,
    or where a corner is not one of its vertices exactly)."""
    if isinstance(part, Box):
        return np.zeros((0, 3), dtype=np.int32)
    corners = part.triangles.reshape(-1, 3)
    match = np.all(corners[:, None, :] == part.vertices[None], axis=2)
    if not np.all(match.any(axis=1)):
        return np.zeros((0, 3), dtype=np.int32)
    return match.argmax(axis=1).reshape(-1, 3)


def load_packed(path) -> Scenario:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise ScenarioError("file", str(path), f"is not a readable compact scenario ({err})") from None
    return _unpack(data)


def _unpack(data: dict) -> Scenario:
    from ._scenario_io import _scenario

    _check_arrays(data)
    if str(data["format"]) != FORMAT:
        raise ScenarioError("format", str(data["format"]), f"unsupported; expected {FORMAT!r}")
    try:
        header = json.loads(str(data["header"]))
    except ValueError as err:
        raise ScenarioError("header", str(data["header"])[:80], f"is not valid JSON ({err})") from None
    if not isinstance(header, dict) or "buildings" in header:
        raise ScenarioError("header", str(data["header"])[:80], "must be a JSON object without 'buildings'")
    return _scenario({**header, "buildings": []}, _buildings(data))


def _check_arrays(data: dict) -> None:
    for name in sorted(set(data) - set(_ARRAYS)):
        raise ScenarioError(name, None, "is not a known array")
    for name, (kinds, ndim, cols) in _ARRAYS.items():
        if name not in data:
            raise ScenarioError(name, None, "is missing")
        a = data[name]
        if a.dtype.kind not in kinds or a.ndim != ndim or (cols is not None and a.shape[1] != cols):
            raise ScenarioError(name, f"{a.dtype} {a.shape}", f"must be {ndim}-D of kind {kinds!r}"
                                + (f" with {cols} columns" if cols else ""))
    for name in ("vertices", "planes"):
        a = data[name]
        if not np.all(np.isfinite(a)) or (a.size and np.abs(a).max() > MAX_LENGTH_M):
            raise ScenarioError(name, "non-finite or far values", f"must be finite, within +-{MAX_LENGTH_M:g}")


def _buildings(data: dict) -> tuple[Building, ...]:
    names, owner, kind = data["names"], data["part_building"].astype(np.int64), data["part_kind"]
    n_b, n_p = len(names), len(owner)
    if n_b > MAX_BUILDINGS:
        raise ScenarioError("names", f"{n_b:,} buildings", f"at most {MAX_BUILDINGS:,} are allowed")
    if len(kind) != n_p or not np.all((kind == 0) | (kind == 1)):
        raise ScenarioError("part_kind", kind.tolist()[:10], f"must hold {n_p} values, each 0 (box) or 1 (polytope)")
    steps = np.diff(owner)
    if (n_p > 0) != (n_b > 0) or (n_p and (owner[0] != 0 or owner[-1] != n_b - 1 or np.any((steps < 0) | (steps > 1)))):
        raise ScenarioError("part_building", owner.tolist()[:10], f"must run 0, 1, ... {n_b - 1} in order, "
                            "every building one part or more")
    vs = _starts(data, "vertex_start", "vertices", n_p)
    ps = _starts(data, "plane_start", "planes", n_p)
    n_v, n_f = np.diff(vs), np.diff(ps)
    poly = kind == 1
    for bad, what in (((~poly) & ((n_v != 2) | (n_f != 0)), "a box has 2 vertex rows (min, max) and no plane"),
                      (poly & (n_v < 4), "a polytope has at least 4 vertices")):
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ScenarioError(_where(owner, k), f"{n_v[k]} vertex rows, {n_f[k]} planes", what)
    verts, planes = data["vertices"].astype(float), data["planes"].astype(float)
    verts.setflags(write=False)
    good = np.zeros(n_p, dtype=bool)
    poly_planes = poly & (n_f >= 4)  # fewer planes bound no volume: qhull then
    good[poly_planes] = _facets_hold(vs[:-1][poly_planes], n_v[poly_planes], ps[:-1][poly_planes], n_f[poly_planes],
                                    verts, planes)
    flat = np.flatnonzero((~poly) & np.any(verts[vs[:-1] + 1] <= verts[np.minimum(vs[:-1], len(verts) - 1)], axis=1))
    if len(flat):
        k = int(flat[0])
        raise ScenarioError(f"{_where(owner, k)}.box.max", verts[vs[k] + 1].tolist(),
                            f"must exceed min {verts[vs[k]].tolist()} on every axis")
    ts = _starts(data, "tri_start", "triangles", n_p)
    tri = data["triangles"].astype(np.int64)
    surface = good & (np.diff(ts) > 0)
    surface[surface] = _surface_holds(vs[:-1][surface], n_v[surface], ps[:-1][surface], n_f[surface],
                                      ts[:-1][surface], np.diff(ts)[surface], verts, planes, tri)
    parts = [_part(owner, k, kind[k], good[k], verts[vs[k]:vs[k + 1]], planes[ps[k]:ps[k + 1]],
                   tri[ts[k]:ts[k + 1]] if surface[k] else None) for k in range(n_p)]
    cuts = np.flatnonzero(steps) + 1
    groups = np.split(np.arange(n_p), cuts) if n_p else []
    out = []
    for i, (group, name) in enumerate(zip(groups, names.tolist())):
        with within(f"buildings[{i}]"):
            out.append(Building(tuple(parts[k] for k in group), name))
    return tuple(out)


def _starts(data: dict, name: str, rows: str, n_parts: int) -> np.ndarray:
    s = data[name].astype(np.int64)
    if len(s) != n_parts + 1 or s[0] != 0 or s[-1] != len(data[rows]) or np.any(np.diff(s) < 0):
        raise ScenarioError(name, s.tolist()[:10], f"must rise from 0 to len({rows}) = {len(data[rows])} "
                            f"in {n_parts + 1} steps")
    return s


def _where(owner: np.ndarray, k: int) -> str:
    i = int(owner[k])
    return f"buildings[{i}].parts[{k - int(np.searchsorted(owner, i))}]"


def _part(owner, k, kind, good, rows, planes, tri):
    if kind == 0:
        return Box(rows[0], rows[1])  # checked above
    if not good:  # the planes do not describe the hull: qhull, as the readable file does
        with within(_where(owner, k)):
            return ConvexPolytope(rows)
    order = np.lexsort(rows.T[::-1])  # ConvexPolytope's order, so that both files give equal parts
    kept = rows[order]
    kept.setflags(write=False)
    a, b = planes[:, :3].copy(), planes[:, 3].copy()
    out = ConvexPolytope._from_facets(kept, a, b)
    if tri is not None:  # checked: the hull's surface
        out.__dict__["triangles"] = rows[tri]
    return out


def _facets_hold(vs, n_v, ps, n_f, verts, planes) -> np.ndarray:
    """Per polytope part (rows ``vs:vs+n_v`` of ``verts``, ``ps:ps+n_f`` of ``planes``): are
    the planes exactly its hull's facets? (the module docstring's test)"""
    out = np.zeros(len(vs), dtype=bool)
    pairs = n_v * n_f
    lo = 0
    while lo < len(vs):  # chunks of parts with at most _PAIRS_PER_CHUNK pairs (at least one part)
        hi = lo + max(1, int(np.searchsorted(np.cumsum(pairs[lo:]), _PAIRS_PER_CHUNK, side="right")))
        out[lo:hi] = _facets_chunk(vs[lo:hi], n_v[lo:hi], ps[lo:hi], n_f[lo:hi], verts, planes)
        lo = hi
    return out


def _facets_chunk(vs, n_v, ps, n_f, verts, planes) -> np.ndarray:
    q = len(vs)
    c = n_v * n_f
    part = np.repeat(np.arange(q), c)
    t = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
    vi = vs[part] + t // n_f[part]  # every (vertex, plane) pair of each part
    pj = ps[part] + t % n_f[part]
    r = np.einsum("ij,ij->i", verts[vi], planes[pj, :3]) - planes[pj, 3]
    v_owner = np.repeat(np.arange(q), n_v)
    v_rows = _rows(vs, n_v)
    scale = 1.0 + _part_max(np.abs(verts[v_rows]).max(axis=1), v_owner, q)
    tol = _ON_PLANE_RTOL * scale[part]
    on = np.abs(r) <= tol
    outside = np.bincount(part, weights=r > tol, minlength=q) > 0
    # local row numbers: vertex rows and plane rows of the chunk, counted over the pairs on a plane
    v_local = np.repeat(np.cumsum(n_v) - n_v, c) + t // n_f[part]
    p_local = np.repeat(np.cumsum(n_f) - n_f, c) + t % n_f[part]
    per_vertex = np.bincount(v_local[on], minlength=int(n_v.sum()))
    per_plane = np.bincount(p_local[on], minlength=int(n_f.sum()))
    thin = (np.bincount(v_owner, weights=per_vertex < 3, minlength=q) > 0) | (
        np.bincount(np.repeat(np.arange(q), n_f), weights=per_plane < 3, minlength=q) > 0)
    edges2 = np.bincount(part, weights=on, minlength=q)  # twice the edges: each edge lies on 2 facets
    euler = 2 * (n_v + n_f - 2) == edges2
    return ~outside & ~thin & euler


def _part_max(values: np.ndarray, owner: np.ndarray, q: int) -> np.ndarray:
    out = np.zeros(q)
    np.maximum.at(out, owner, values)
    return out


def _surface_holds(vs, n_v, ps, n_f, ts, n_t, verts, planes, tri) -> np.ndarray:
    """Per polytope part whose planes hold: do its triangles (rows ``ts:ts+n_t`` of ``tri``,
    indices of its vertex rows) cover its boundary once? (the module docstring's test)"""
    out = np.zeros(len(vs), dtype=bool)
    pairs = n_t * n_f
    lo = 0
    while lo < len(vs):  # chunks of parts with at most _PAIRS_PER_CHUNK pairs (at least one part)
        hi = lo + max(1, int(np.searchsorted(np.cumsum(pairs[lo:]), _PAIRS_PER_CHUNK, side="right")))
        k = slice(lo, hi)
        out[k] = _surface_chunk(vs[k], n_v[k], ps[k], n_f[k], ts[k], n_t[k], verts, planes, tri)
        lo = hi
    return out


def _surface_chunk(vs, n_v, ps, n_f, ts, n_t, verts, planes, tri) -> np.ndarray:
    q = len(vs)
    owner = np.repeat(np.arange(q), n_t)
    given = tri[_rows(ts, n_t)]
    bad = np.bincount(owner, weights=np.any((given < 0) | (given >= n_v[owner, None]), axis=1), minlength=q) > 0
    bad |= n_t != 2 * n_v - 4
    local = np.clip(given, 0, np.maximum(n_v[owner, None] - 1, 0))
    # each directed edge once, and its reverse present: a closed, consistently oriented surface
    m = int(n_v.max(initial=1))
    a, b = local, np.roll(local, -1, axis=1)
    keys = np.sort(((owner[:, None] * m + a) * m + b).ravel())
    bad |= np.bincount(keys[1:][keys[1:] == keys[:-1]] // (m * m), minlength=q)[:q] > 0
    reverse = ((owner[:, None] * m + b) * m + a).ravel()
    found = keys[np.minimum(np.searchsorted(keys, reverse), len(keys) - 1)] == reverse
    bad |= np.bincount(np.repeat(owner, 3)[~found], minlength=q) > 0
    # each triangle on one of the part's facet planes, facing out of it: the plane its normal
    # points along (cosine near 1; others are far from it on a hull), its 3 corners on that plane
    pts = verts[vs[owner, None] + local]  # (T, 3, 3)
    normal = np.cross(pts[:, 1] - pts[:, 0], pts[:, 2] - pts[:, 0])
    length = np.linalg.norm(normal, axis=1)
    unit = normal / np.where(length > 0, length, 1.0)[:, None]
    c = n_t * n_f
    pair = np.repeat(np.arange(q), c)
    t = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
    ti = np.repeat(np.cumsum(n_t) - n_t, c) + t // n_f[pair]  # (triangle, plane) pairs of each part
    pj = ps[pair] + t % n_f[pair]
    along = np.einsum("ij,ij->i", unit[ti], planes[pj, :3]) > 1.0 - 1e-9
    ti, pj, pair = ti[along], pj[along], pair[along]
    scale = 1.0 + _part_max(np.abs(pts).max(axis=(1, 2)), owner, q)
    resid = np.einsum("ikj,ij->ik", pts[ti], planes[pj, :3]) - planes[pj, 3][:, None]
    on = np.all(np.abs(resid) <= (_ON_PLANE_RTOL * scale[pair])[:, None], axis=1)
    held = np.bincount(ti[on], minlength=len(owner)) > 0
    bad |= np.bincount(owner, weights=~held | (length <= 0), minlength=q) > 0
    return ~bad


def _rows(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """The row numbers ``starts[i] ... starts[i] + counts[i] - 1`` of every i, in order."""
    return np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
