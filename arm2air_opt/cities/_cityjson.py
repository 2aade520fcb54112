"""Import real CityJSON city models (versions 1.0, 1.1 and 2.0, as one document or as a
CityJSONSeq stream of features) as relay Scenarios.

Obstacles. Only ``Building`` and ``BuildingPart`` city objects are obstacles; roads,
vegetation, water, bridges and the rest are ignored. A Building with BuildingPart children
that carry geometry is represented by those parts (its own geometry, if any, is then not
counted a second time); otherwise by its own geometry. A BuildingPart without a Building
above it is a building of its own. Of an object's geometries (one per LoD) the one with the
requested ``lod`` is used when present, else the one with the highest LoD. Solid,
MultiSolid, CompositeSolid, MultiSurface and CompositeSurface geometries are read; other
types (points, lines, template instances) are ignored.

Each part is handed to the site layer (:mod:`._site`) as its vertices and becomes their
convex hull there (conservative for line of sight). Parts whose vertices span no volume (flat
surfaces, fewer than 4 points) are skipped and reported in one :class:`CityJSONWarning` with
their count and first ids.

Coordinates. Vertices are read as ``int * transform.scale + transform.translate`` (or as
they are, without a ``transform``), in the file's CRS and units (metres for the Dutch
files). The crop, the shift to a local frame (recorded as
``Provenance(family="cityjson", source=<file name>, origin=...)``), the altitude corridor and
the endpoints are the site layer's, shared by every importer: see its docstring.
"""

from __future__ import annotations

import importlib.resources
import json
import warnings
from itertools import chain
from pathlib import Path

import numpy as np

from .. import _validate as v
from .._errors import ScenarioError, within
from ..scene._scenario import Scenario
from ._site import meets, site_options, site_scenario, spans_volume

__all__ = ["CityJSONWarning", "import_cityjson", "shipped_city"]

_VERSIONS = ("1.0", "1.1", "2.0")
# Nesting levels of ``boundaries`` down to the vertex indices, per geometry type.
_DEPTH = {"MultiSurface": 3, "CompositeSurface": 3, "Solid": 4, "MultiSolid": 5, "CompositeSolid": 5}
_SHIPPED = {"delft": "delft.json", "rotterdam": "rotterdam_subset.json", "denhaag": "DH_01_subs.city.json"}
_WARN_IDS = 5
_KINDS = ("Building", "BuildingPart")  # the obstacles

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
        path: a CityJSON file (1.0, 1.1, 2.0), or a CityJSONSeq stream (``.jsonl``: a
            CityJSON header line, then one ``CityJSONFeature`` per line), read line by line.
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
    options = site_options(
        gateway=gateway, target=target, crop=crop, relays=relays, r_max=r_max, d_safe=d_safe, altitude=altitude
    )
    wanted_lod = None if lod is None else _lod_value(lod, "lod")

    raw, skipped = _read_buildings(path, wanted_lod, options.rect)
    raw, degenerate = _drop_degenerate(raw)
    skipped += degenerate
    if skipped:
        warnings.warn(
            f"{path.name}: skipped {len(skipped)} building object(s) with degenerate or no usable "
            f"geometry, e.g. {skipped[:_WARN_IDS]}",
            CityJSONWarning,
            stacklevel=2,
        )
    if not raw and options.rect is not None:
        raise ScenarioError("crop", options.rect.tolist(), "keeps no building")
    if not raw:
        raise ScenarioError("CityObjects", path.name, "contains no Building or BuildingPart with a solid geometry")
    pieces = [(name, [p for _, p in parts]) for name, parts in raw]
    return site_scenario(pieces, options, family="cityjson", source=path.name)


# --- reading ------------------------------------------------------------------------------


def _read_buildings(path: Path, lod: float | None, rect) -> tuple[list[tuple[str, Parts]], list[str]]:
    """The buildings' parts of a CityJSON file or a CityJSONSeq stream (see ``import_cityjson``)
    that meet the crop ``rect`` (all without one), cropped before any hull is computed.

    A stream is read a line at a time, so memory holds only the buildings kept. A document
    is parsed whole (JSON has no index to seek in); its vertices become one array at once."""
    if _is_sequence(path):
        return _read_sequence(path, lod, rect)
    doc = _read_document(path)
    verts = _vertices(doc)
    doc["vertices"] = None  # the parsed lists: the largest part of the document
    return _cropped(*_building_parts(doc["CityObjects"], verts, lod), rect)


def _cropped(raw: list[tuple[str, Parts]], skipped: list[str], rect) -> tuple[list[tuple[str, Parts]], list[str]]:
    """The buildings that meet ``rect`` (the site layer's test, done here before the hulls)."""
    if rect is None:
        return raw, skipped
    return [(name, parts) for name, parts in raw if meets([p for _, p in parts], rect)], skipped


def _is_sequence(path: Path) -> bool:
    """Whether the file is a CityJSONSeq stream: a first line that is a whole JSON object
    (a CityJSON file's first line is not, unless the file is that one line)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            first, rest = f.readline(), f.read(4096)
    except OSError:
        return False        # the reader below says why, naming the file
    if not rest.strip():
        return False
    try:
        return isinstance(json.loads(first), dict)
    except ValueError:
        return False


def _read_sequence(path: Path, lod: float | None, rect) -> tuple[list[tuple[str, Parts]], list[str]]:
    """A CityJSONSeq stream, one line at a time: the header's transform applies to every
    feature, whose vertex indices refer to its own ``vertices``. Errors name the file and
    line (``"delft.jsonl line 4.CityObjects.b1.geometry"``)."""
    raw, skipped = [], []
    with open(path, encoding="utf-8", errors="replace") as f:
        first = _line_json(f.readline(), path, 1)  # its error names the file and the line already
        with within(f"{path.name} line 1"):
            header = _document(first, path, sequence=True)
            transform = _transform(header)
        for number, line in enumerate(f, start=2):
            if not line.strip():
                continue
            feature = _line_json(line, path, number)
            where = f"{path.name} line {number}"
            if not isinstance(feature, dict) or feature.get("type") != "CityJSONFeature":
                raise ScenarioError(where, feature, "must be a CityJSONFeature object")
            objects = feature.get("CityObjects")
            if not isinstance(objects, dict) or not all(isinstance(o, dict) for o in objects.values()):
                raise ScenarioError(f"{where}.CityObjects", objects, "must be a JSON object of city objects")
            with within(where):
                verts = _vertices({"vertices": feature.get("vertices")}, transform)
                parts, empty = _cropped(*_building_parts(objects, verts, lod), rect)
            raw += parts
            skipped += empty
    return raw, skipped


def _line_json(line: str, path: Path, number: int):
    try:
        return json.loads(line)
    except ValueError as err:
        raise ScenarioError("file", str(path), f"line {number} is not valid JSON ({err})") from None


def _read_document(path: Path) -> dict:
    return _document(v.read_json(path), path)


def _document(doc, path: Path, *, sequence: bool = False) -> dict:
    """``doc`` checked as a CityJSON object (a stream's header: its CityObjects may be empty)."""
    if not isinstance(doc, dict):
        raise ScenarioError("file", str(path), "is not a CityJSON object")
    if doc.get("type") != "CityJSON":
        where = " on a stream's first line" if sequence else ""
        raise ScenarioError("type", doc.get("type"), f"must be 'CityJSON'{where}")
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


def _vertices(doc: dict, transform=None) -> np.ndarray:
    """Real coordinates (V, 3) in the source CRS: ``int * scale + translate``, or as given;
    ``transform``: the document's, already checked by :func:`_transform` (a stream's header)."""
    verts = v.array(doc["vertices"], "vertices", (None, 3))
    scale, translate = _transform(doc) if transform is None else transform
    return verts if scale is None else verts * scale + translate


def _transform(doc: dict) -> tuple[np.ndarray | None, np.ndarray | None]:
    transform = doc.get("transform")
    if transform is None:
        return None, None
    if not isinstance(transform, dict):
        raise ScenarioError("transform", transform, "must be a JSON object")
    return v.vec3(transform.get("scale"), "transform.scale"), v.vec3(transform.get("translate"), "transform.translate")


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
    for _ in range(depth):  # type sets and chain: C speed, most of a big stream's reading otherwise
        if set(map(type, level)) - {list}:
            raise ScenarioError(where, boundaries, f"boundaries must nest {depth} lists deep for this type")
        level = list(chain.from_iterable(level))
    if set(map(type, level)) - {int}:  # exactly int: True is not an index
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
    kinds = _KINDS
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
            if spans_volume(pts):
                good.append((key, pts))
            else:
                dropped.append(key)
        if good:
            kept.append((name, good))
    return kept, dropped
