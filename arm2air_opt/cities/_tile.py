"""Big real cities from small ones: copies of a CityJSON city laid out on a grid.

Real tiles of thousands of buildings (3D BAG publishes them) are too large to ship; a grid of
translated copies of a shipped city is as real building by building, and as large as asked.
The copies are written as a CityJSONSeq stream (``.jsonl``: a header line with the source's
``transform``, then one ``CityJSONFeature`` per root city object and copy) or as one CityJSON
document (any other suffix), so that both import paths can be tested and timed on it.

Copy ``(i, j)`` is shifted by ``(i * step_x, j * step_y, 0)``, the step being the source's
horizontal extent plus ``gap`` metres, rounded to the quantisation of ``transform.scale``, so
that copies never overlap. Object ids get the suffix ``@i.j`` (children and parents too).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .. import _validate as v
from .._errors import ScenarioError
from ._cityjson import _KINDS, _read_document

__all__ = ["tile_cityjson"]


def tile_cityjson(source, out, *, nx: int, ny: int, gap: float = 20.0, buildings_only: bool = True) -> Path:
    """Write ``nx * ny`` translated copies of the CityJSON file ``source`` to ``out``.

    Args:
        source: a CityJSON document (1.0, 1.1, 2.0), e.g. ``shipped_city("delft")``.
        out: the file to write: CityJSONSeq when its name ends in ``.jsonl``, else one document.
        nx, ny: copies along x and y (at least 1 each).
        gap: metres between neighbouring copies' extents (a street; >= 0).
        buildings_only: keep only ``Building`` and ``BuildingPart`` objects (the obstacles),
            which keeps the file about as small as its buildings.

    Returns:
        ``out`` as a Path. Raises ScenarioError naming the field of a bad argument or source.
    """
    nx = v.integer(nx, "nx", minimum=1)
    ny = v.integer(ny, "ny", minimum=1)
    gap = v.non_negative(gap, "gap")
    src = Path(source)
    doc = _read_document(src)
    objects = {k: o for k, o in doc["CityObjects"].items() if not buildings_only or o.get("type") in _KINDS}
    if not objects:
        raise ScenarioError("CityObjects", src.name, "has nothing to tile")
    quantised = isinstance(doc.get("transform"), dict)  # integers times transform.scale, else metres
    kind = np.int64 if quantised else float
    verts = np.asarray(doc["vertices"], dtype=kind)
    scale = v.vec3(doc["transform"].get("scale"), "transform.scale") if quantised else np.ones(3)
    features = [_feature(root, objects, verts) for root in _roots(objects)]
    used = np.vstack([f[1] for f in features if len(f[1])])
    span = (used[:, :2].max(axis=0) - used[:, :2].min(axis=0)) * scale[:2]
    step = (span + gap) / scale[:2]  # in the file's units
    step = np.round(step).astype(np.int64) if quantised else step
    header = {k: x for k, x in doc.items() if k not in ("CityObjects", "vertices", "metadata")}
    copies = [(i, j) for j in range(ny) for i in range(nx)]
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8") as f:
        if path.suffix == ".jsonl":
            f.write(json.dumps({**header, "CityObjects": {}, "vertices": []}) + "\n")
            for line in _features(features, copies, step):
                f.write(json.dumps(line, separators=(",", ":")) + "\n")
        else:
            json.dump(_document(header, features, copies, step), f, separators=(",", ":"))
    return path


def _roots(objects: dict) -> list[str]:
    """The objects that no kept object lists as a child and that name no kept parent."""
    children = {c for o in objects.values() for c in o.get("children") or []}
    return [k for k, o in objects.items() if k not in children and not set(o.get("parents") or []) & set(objects)]


def _feature(root: str, objects: dict, verts: np.ndarray) -> tuple[dict, np.ndarray]:
    """``root`` and its kept descendants as one feature: ``({id: object}, local vertices)``,
    the boundaries renumbered from 0 in the order the vertices are first met."""
    index: dict[int, int] = {}

    def renumber(b):
        return [renumber(x) for x in b] if isinstance(b, list) else index.setdefault(b, len(index))

    out, stack, seen = {}, [root], set()
    while stack:
        key = stack.pop()
        if key in seen or key not in objects:
            continue
        seen.add(key)
        obj = dict(objects[key])
        obj["geometry"] = [{**g, "boundaries": renumber(g.get("boundaries", []))} for g in obj.get("geometry") or []]
        out[key] = obj
        stack += list(obj.get("children") or [])
    local = verts[np.fromiter(index, dtype=np.int64, count=len(index))] if index else verts[:0]
    return out, local


def _renamed(objects: dict, suffix: str) -> dict:
    def ids(keys):
        return [f"{k}{suffix}" for k in keys]

    out = {}
    for key, obj in objects.items():
        obj = dict(obj)
        for link in ("children", "parents"):
            if obj.get(link):
                obj[link] = ids(obj[link])
        out[f"{key}{suffix}"] = obj
    return out


def _features(features, copies, step) -> Iterator[dict]:
    for i, j in copies:
        shift = np.array([i * step[0], j * step[1], 0], dtype=step.dtype)
        suffix = f"@{i}.{j}"
        for objects, local in features:
            root = next(iter(objects))
            yield {"type": "CityJSONFeature", "id": f"{root}{suffix}", "CityObjects": _renamed(objects, suffix),
                   "vertices": (local + shift).tolist()}


def _document(header: dict, features, copies, step) -> dict:
    """One document: every feature's vertices appended, its boundaries offset to match."""

    def offset(b, k):
        return [offset(x, k) for x in b] if isinstance(b, list) else b + k

    objects, chunks, count = {}, [], 0
    for line in _features(features, copies, step):
        for key, obj in line["CityObjects"].items():
            obj["geometry"] = [{**g, "boundaries": offset(g["boundaries"], count)} for g in obj["geometry"]]
            objects[key] = obj
        chunks.append(np.asarray(line["vertices"]).reshape(-1, 3))
        count += len(chunks[-1])
    return {**header, "CityObjects": objects, "vertices": np.vstack(chunks).tolist()}
