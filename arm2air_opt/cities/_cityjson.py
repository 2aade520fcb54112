"""Import real CityJSON city models (versions 1.0, 1.1 and 2.0) as relay Scenarios.

Obstacles. Only ``Building`` and ``BuildingPart`` city objects are obstacles; roads,
vegetation, water, bridges and the rest are ignored. A Building with BuildingPart children
that carry geometry is represented by those parts (its own geometry, if any, is then not
counted a second time); otherwise by its own geometry. A BuildingPart without a Building
above it is a building of its own. Of an object's geometries (one per LoD) the one with the
requested ``lod`` is used when present, else the one with the highest LoD. Solid,
MultiSolid, CompositeSolid, MultiSurface and CompositeSurface geometries are read; other
types (points, lines, template instances) are ignored.

Each part becomes the *convex hull* of its vertices. The hull contains the part, so it is
conservative for line of sight: every segment that the real building blocks is blocked by
the hull as well (a hull may block more: courtyards, L-shaped footprints and the space under
a gable become solid). A chain with line of sight among the hulls has it in the real city.
Parts whose vertices span no volume (flat surfaces, fewer than 4 points) are skipped and
reported in one :class:`CityJSONWarning` with their count and first ids.

Coordinates. Vertices are read as ``int * transform.scale + transform.translate`` (or as
they are, without a ``transform``), in the file's CRS and units (metres for the Dutch
files). They are then shifted to a local frame: the workspace's minimum horizontal corner
becomes (0, 0) and the lowest building vertex z = 0. The source point that became the local
origin is recorded in ``Provenance(family="cityjson", source=<file name>, origin=...)``.

Endpoints, when not given, are chosen deterministically: along the workspace's longer
horizontal axis, on both sides of its centre, about ``min(0.8 L, 0.6 (N+1) r_max)`` apart
(so that N relays can bridge them), the gateway at ``z_min`` and the target mid-corridor.
Offsets along the axis (both points together) and sideways (each on its own) are searched on
a grid, least offset first, for a pair with both points clear of every building by
``d_safe`` and by the line-of-sight clearance; a pair whose straight segment is blocked is
preferred, so that the problem is not trivial. Given endpoints closer to a building than the
clearance (``CLEARANCE_PER_RANGE * r_max``, 0.25 m at 13.5 m) are refused, naming the endpoint,
the building and the clearance: no hop could leave them.
"""

from __future__ import annotations

import importlib.resources
import warnings
from pathlib import Path

import numpy as np

from .. import _validate as v
from .._errors import ScenarioError
from ..scene._channel import ChannelModel
from ..scene._geometry import Building, ConvexPolytope, ObstacleSet, segments_blocked
from ..scene._scenario import CLEARANCE_PER_RANGE, Provenance, Scenario, Workspace

__all__ = ["CityJSONWarning", "import_cityjson", "shipped_city"]

_VERSIONS = ("1.0", "1.1", "2.0")
# Nesting levels of ``boundaries`` down to the vertex indices, per geometry type.
_DEPTH = {"MultiSurface": 3, "CompositeSurface": 3, "Solid": 4, "MultiSolid": 5, "CompositeSolid": 5}
_SHIPPED = {"delft": "delft.json", "rotterdam": "rotterdam_subset.json", "denhaag": "DH_01_subs.city.json"}
_DEFAULT_Z_MIN_M = 3.0
_MIN_CORRIDOR_M = 3.0
_TOP_MARGIN_M = 5.0
_SEARCH_STEPS = 41  # grid values per axis of the endpoint search (odd: includes offset 0)
_PAIRS_PER_TEST = 4096  # endpoint pairs tested at once for a blocked straight line
_WARN_IDS = 5

Parts = list[tuple[str, np.ndarray]]  # (city object id, its vertices (k, 3)) per part


class CityJSONWarning(UserWarning):
    """Something in a CityJSON file was skipped on import."""


def shipped_city(name: str) -> Path:
    """The path of a CityJSON file shipped with the package: "delft", "rotterdam", "denhaag"."""
    if name not in _SHIPPED:
        raise ScenarioError("name", name, f"must be one of {sorted(_SHIPPED)}")
    path = Path(str(importlib.resources.files("arm2air_opt.cities") / "data" / "cityjson" / _SHIPPED[name]))
    if not path.is_file():
        raise FileNotFoundError(f"shipped city file missing: {path}")
    return path


def import_cityjson(
    path: str | Path,
    *,
    gateway=None,
    target=None,
    crop=None,
    relays: int = 7,
    r_max: float = 13.5,
    d_safe: float = 1.5,
    altitude=None,
    lod=None,
) -> Scenario:
    """A Scenario with the buildings of a CityJSON file (see the module docstring).

    Args:
        path: a CityJSON file (1.0, 1.1, 2.0; not a ``.jsonl`` feature stream).
        gateway, target: local coordinates (x, y, z), metres; both or neither. Default:
            chosen automatically.
        crop: ``(xmin, ymin, xmax, ymax)`` in source coordinates; keeps the buildings whose
            horizontal bounding box meets it and makes it the workspace's horizontal extent.
        relays, r_max, d_safe: as in :class:`Scenario`; the channel is
            ``ChannelModel.paper(r_max)``.
        altitude: ``(z_min, z_max)`` in local metres. Default: ``z_min = 3`` and ``z_max``
            the 75th percentile of building tops, at least ``z_min + 3``.
        lod: the level of detail to use where an object has it (e.g. ``"1.2"`` or ``2``).

    Raises:
        ScenarioError: naming the field ("file", "type", "version", "CityObjects",
            "vertices", "crop", "altitude", "gateway", "target", ...); a given gateway or
            target inside a building or within the clearance of one names the building.
    """
    path = Path(path)
    relays = v.integer(relays, "relays", minimum=1)
    r_max = v.positive(r_max, "r_max")
    d_safe = v.non_negative(d_safe, "d_safe")
    if (gateway is None) != (target is None):
        missing = "gateway" if gateway is None else "target"
        raise ScenarioError(missing, None, "give both gateway and target, or neither")
    rect = _crop_rect(crop)
    wanted_lod = None if lod is None else _lod_value(lod, "lod")

    doc = _read_document(path)
    verts = _vertices(doc)
    raw, skipped = _building_parts(doc["CityObjects"], verts, wanted_lod)
    raw, degenerate = _drop_degenerate(raw)
    skipped += degenerate
    if skipped:
        warnings.warn(
            f"{path.name}: skipped {len(skipped)} building object(s) with degenerate or no usable "
            f"geometry, e.g. {skipped[:_WARN_IDS]}",
            CityJSONWarning,
            stacklevel=2,
        )
    if not raw:
        raise ScenarioError("CityObjects", path.name, "contains no Building or BuildingPart with a solid geometry")
    if rect is not None:
        raw = [(name, parts) for name, parts in raw if _meets(parts, rect)]
        if not raw:
            raise ScenarioError("crop", rect.tolist(), "keeps no building")

    pts = np.vstack([p for _, parts in raw for _, p in parts])
    lo_xy = rect[:2] if rect is not None else pts[:, :2].min(axis=0)
    hi_xy = rect[2:] if rect is not None else pts[:, :2].max(axis=0)
    origin = np.array([lo_xy[0], lo_xy[1], pts[:, 2].min()])
    buildings = tuple(
        Building(tuple(ConvexPolytope(p - origin) for _, p in parts), name=name) for name, parts in raw
    )
    tops = np.array([b.height for b in buildings])
    z_min, z_max = _altitude(altitude, tops)
    workspace = Workspace(
        min=np.zeros(3),
        max=[hi_xy[0] - lo_xy[0], hi_xy[1] - lo_xy[1], max(tops.max(), z_max) + _TOP_MARGIN_M],
        z_min=z_min,
        z_max=z_max,
    )
    if gateway is None:
        obstacles = ObstacleSet.from_buildings(buildings)
        keep = max(d_safe, CLEARANCE_PER_RANGE * r_max)  # the clearance Scenario will require
        gateway, target = _choose_endpoints(workspace, obstacles, relays, r_max, keep)
    return Scenario(
        gateway=gateway,
        target=target,
        buildings=buildings,
        workspace=workspace,
        relays=relays,
        r_max=r_max,
        d_safe=d_safe,
        channel=ChannelModel.paper(r_max_m=r_max),
        provenance=Provenance(
            family="cityjson", source=path.name, origin=tuple(origin.tolist()), scale_h=1.0, scale_v=1.0
        ),
    )


# --- reading ------------------------------------------------------------------------------


def _read_document(path: Path) -> dict:
    doc = v.read_json(path)
    if not isinstance(doc, dict):
        raise ScenarioError("file", str(path), "is not a CityJSON object")
    if doc.get("type") != "CityJSON":
        raise ScenarioError("type", doc.get("type"), "must be 'CityJSON' (feature streams are not supported)")
    version = doc.get("version")
    if not isinstance(version, str) or ".".join(version.split(".")[:2]) not in _VERSIONS:
        raise ScenarioError("version", version, f"unsupported; expected one of {list(_VERSIONS)}")
    for key in ("CityObjects", "vertices"):
        if key not in doc:
            raise ScenarioError(key, None, "is missing")
    objects = doc["CityObjects"]
    if not isinstance(objects, dict) or not all(isinstance(o, dict) for o in objects.values()):
        raise ScenarioError("CityObjects", objects, "must be a JSON object of city objects (objects)")
    return doc


def _vertices(doc: dict) -> np.ndarray:
    """Real coordinates (V, 3) in the source CRS: ``int * scale + translate``, or as given."""
    verts = v.array(doc["vertices"], "vertices", (None, 3))
    transform = doc.get("transform")
    if transform is None:
        return verts
    if not isinstance(transform, dict):
        raise ScenarioError("transform", transform, "must be a JSON object")
    scale = v.vec3(transform.get("scale"), "transform.scale")
    translate = v.vec3(transform.get("translate"), "transform.translate")
    return verts * scale + translate


def _lod_value(lod: object, field: str) -> float:
    try:
        return float(lod)
    except (TypeError, ValueError):
        raise ScenarioError(field, lod, "must be a level of detail such as 2 or '1.2'") from None


def _choose_geometry(obj: dict, lod: float | None) -> dict | None:
    """The geometry with the requested LoD if present, else the highest LoD; None if none."""
    geoms = [g for g in obj.get("geometry") or [] if isinstance(g, dict) and g.get("type") in _DEPTH]
    if not geoms:
        return None

    def level(g: dict) -> float:
        try:
            return float(g.get("lod"))
        except (TypeError, ValueError):
            return -np.inf

    matching = [g for g in geoms if lod is not None and level(g) == lod]
    return matching[0] if matching else max(geoms, key=level)


def _indices(boundaries: object, depth: int, n_vertices: int, where: str) -> np.ndarray:
    """The distinct vertex indices of ``boundaries``, nested ``depth`` lists deep."""
    level = [boundaries]
    for _ in range(depth):
        if not all(isinstance(item, list) for item in level):
            raise ScenarioError(where, boundaries, f"boundaries must nest {depth} lists deep for this type")
        level = [x for item in level for x in item]
    if not all(isinstance(i, int) and not isinstance(i, bool) for i in level):
        raise ScenarioError(where, boundaries, "boundaries must end in integer vertex indices")
    idx = np.unique(np.array(level, dtype=np.int64))
    if len(idx) and (idx[0] < 0 or idx[-1] >= n_vertices):
        raise ScenarioError(where, idx.tolist(), f"vertex indices must lie in [0, {n_vertices})")
    return idx


def _building_parts(
    objects: dict, verts: np.ndarray, lod: float | None
) -> tuple[list[tuple[str, Parts]], list[str]]:
    """(building id, parts) per Building (and per BuildingPart without a building above it),
    and the ids of buildings with no usable geometry at all."""
    kinds = ("Building", "BuildingPart")
    children: dict[str, list[str]] = {k: list(o.get("children") or []) for k, o in objects.items()}
    for key, obj in objects.items():  # a part may name its parent without being listed as a child
        for parent in obj.get("parents") or []:
            if parent in children and key not in children[parent]:
                children[parent].append(key)
    has_parent = {c for k, cs in children.items() if objects[k].get("type") in kinds for c in cs}

    def own(key: str) -> Parts:
        geom = _choose_geometry(objects[key], lod)
        if geom is None:
            return []
        idx = _indices(geom.get("boundaries"), _DEPTH[geom["type"]], len(verts), f"CityObjects.{key}.geometry")
        return [(key, verts[idx])] if len(idx) else []

    def sub_parts(key: str, seen: set[str]) -> Parts:
        out: Parts = []
        for child in children[key]:
            if child in objects and child not in seen and objects[child].get("type") == "BuildingPart":
                seen.add(child)
                out += own(child) + sub_parts(child, seen)
        return out

    result, empty = [], []
    for key, obj in objects.items():
        if obj.get("type") == "Building" or (obj.get("type") == "BuildingPart" and key not in has_parent):
            parts = sub_parts(key, {key}) or own(key)
            if parts:
                result.append((key, parts))
            else:
                empty.append(key)
    return result, empty


def _drop_degenerate(raw: list[tuple[str, Parts]]) -> tuple[list[tuple[str, Parts]], list[str]]:
    """Drop the parts whose vertices span no volume (and buildings left without parts)."""
    kept, dropped = [], []
    for name, parts in raw:
        good = []
        for key, pts in parts:
            try:
                ConvexPolytope(pts - pts.min(axis=0))
                good.append((key, pts))
            except ScenarioError:
                dropped.append(key)
        if good:
            kept.append((name, good))
    return kept, dropped


# --- options --------------------------------------------------------------------------------


def _crop_rect(crop) -> np.ndarray | None:
    if crop is None:
        return None
    rect = v.array(crop, "crop", (4,))
    if rect[0] >= rect[2] or rect[1] >= rect[3]:
        raise ScenarioError("crop", rect.tolist(), "needs xmin < xmax and ymin < ymax")
    return rect


def _meets(parts: Parts, rect: np.ndarray) -> bool:
    """Does the horizontal bounding box of the building meet the rectangle (closed)?"""
    pts = np.vstack([p for _, p in parts])
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    return bool(np.all(lo <= rect[2:]) and np.all(hi >= rect[:2]))


def _altitude(altitude, tops: np.ndarray) -> tuple[float, float]:
    if altitude is not None:
        z_min, z_max = v.array(altitude, "altitude", (2,))
        return float(z_min), float(z_max)
    z_min = _DEFAULT_Z_MIN_M
    return z_min, max(float(np.percentile(tops, 75)), z_min + _MIN_CORRIDOR_M)


# --- endpoints --------------------------------------------------------------------------------


def _choose_endpoints(ws: Workspace, obstacles: ObstacleSet, relays: int, r_max: float, keep_m: float):
    """A deterministic (gateway, target) pair at least ``keep_m`` from every building;
    blocked if possible.

    Both points move together along the longer axis ``u`` (offset ``du``) and each on its own
    across it (``dw_g``, ``dw_t``, at most half the separation apart); pairs with the least
    total offset come first.
    """
    size = ws.size[:2]
    u = int(np.argmax(size))
    w = 1 - u
    sep = min(0.8 * size[u], 0.6 * (relays + 1) * r_max)
    reach_u = (size[u] - sep) / 2 - min(keep_m, 0.05 * size[u])
    reach_w = size[w] / 2 - min(keep_m, 0.25 * size[w])
    du = np.linspace(-reach_u, reach_u, _SEARCH_STEPS)
    dw = np.linspace(-reach_w, reach_w, _SEARCH_STEPS)

    def grid(shift_u: float, z: float) -> np.ndarray:  # (steps, steps, 3): [i_u, i_w]
        pts = np.empty((len(du), len(dw), 3))
        pts[..., u] = (ws.min[u] + ws.max[u]) / 2 + shift_u + du[:, None]
        pts[..., w] = (ws.min[w] + ws.max[w]) / 2 + dw[None, :]
        pts[..., 2] = z
        return pts

    g = grid(-sep / 2, ws.z_min)
    t = grid(sep / 2, (ws.z_min + ws.z_max) / 2)
    g_ok = (obstacles.building_containing(g.reshape(-1, 3), grow=keep_m) < 0).reshape(g.shape[:2])
    t_ok = (obstacles.building_containing(t.reshape(-1, 3), grow=keep_m) < 0).reshape(t.shape[:2])
    ok = g_ok[:, :, None] & t_ok[:, None, :] & (np.abs(dw[:, None] - dw[None, :]) <= sep / 2)[None]
    i_u, i_g, i_t = np.nonzero(ok)
    if len(i_u) == 0:
        raise ScenarioError(
            "gateway", None, "found no gateway/target pair clear of the buildings; give them explicitly"
        )
    order = np.argsort(du[i_u] ** 2 + dw[i_g] ** 2 + dw[i_t] ** 2, kind="stable")
    starts, ends = g[i_u[order], i_g[order]], t[i_u[order], i_t[order]]
    for lo in range(0, len(order), _PAIRS_PER_TEST):  # the first blocked pair, if any
        chunk = slice(lo, lo + _PAIRS_PER_TEST)
        blocked, _ = segments_blocked(starts[chunk], ends[chunk], obstacles)
        if len(blocked):
            return starts[lo + blocked.min()], ends[lo + blocked.min()]
    return starts[0], ends[0]
