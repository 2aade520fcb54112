"""CityJSON import: the shipped real cities against oracles computed here from the raw JSON,
synthetic files for versions, geometry types and LoD choice, and bad input."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from arm2air_opt import ScenarioError, evaluate, load_scenario, save_scenario, straight_chain
from arm2air_opt.cities._cityjson import CityJSONWarning, import_cityjson, shipped_city

CITIES = ("delft", "rotterdam", "denhaag")
KINDS = ("Building", "BuildingPart")


# --- oracles, written from the CityJSON spec without the importer's helpers --------------------


def _flat(nested) -> list[int]:
    """Every integer in a nested list, at any depth."""
    return [nested] if isinstance(nested, int) else [i for x in nested for i in _flat(x)]


def _real_vertices(doc: dict) -> np.ndarray:
    verts = np.array(doc["vertices"], dtype=float)
    t = doc.get("transform")
    return verts * t["scale"] + t["translate"] if t else verts


def _object_points(doc: dict, key: str) -> np.ndarray:
    idx = sorted({i for g in doc["CityObjects"][key].get("geometry", []) for i in _flat(g["boundaries"])})
    return _real_vertices(doc)[idx]


def _building_points(doc: dict) -> np.ndarray:
    """All vertices of Building and BuildingPart objects, in source coordinates."""
    keys = [k for k, o in doc["CityObjects"].items() if o["type"] in KINDS]
    return np.vstack([_object_points(doc, k) for k in keys if doc["CityObjects"][k].get("geometry")])


# --- fixtures ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def docs() -> dict:
    return {name: json.loads(shipped_city(name).read_text(encoding="utf-8")) for name in CITIES}


@pytest.fixture(scope="module")
def imported() -> dict:
    """Each shipped city imported once with defaults, and the CityJSONWarnings it raised."""
    out = {}
    for name in CITIES:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            scn = import_cityjson(shipped_city(name))
        out[name] = (scn, [w for w in caught if issubclass(w.category, CityJSONWarning)])
    return out


# --- the shipped cities ----------------------------------------------------------------------


def test_shipped_files_exist_with_licence():
    folder = shipped_city("delft").parent
    assert {"delft.json", "rotterdam_subset.json", "DH_01_subs.city.json", "LICENSE-cjio-MIT.txt",
            "README.md"} <= {p.name for p in folder.iterdir()}
    assert "MIT License" in (folder / "LICENSE-cjio-MIT.txt").read_text(encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        shipped_city("amsterdam")
    assert err.value.field == "name"


@pytest.mark.parametrize("name", CITIES)
def test_one_obstacle_per_building_object(name, docs, imported):
    scn, caught = imported[name]
    building_ids = [k for k, o in docs[name]["CityObjects"].items() if o["type"] == "Building"]
    # No shipped geometry is degenerate: nothing is skipped, so the counts match exactly.
    assert caught == []
    assert len(scn.buildings) == len(building_ids)
    assert sorted(b.name for b in scn.buildings) == sorted(building_ids)


def test_building_counts_as_documented(imported):
    assert {name: len(imported[name][0].buildings) for name in CITIES} == {
        "delft": 160, "rotterdam": 16, "denhaag": 4,
    }


@pytest.mark.parametrize("name", CITIES)
def test_local_frame_matches_the_raw_vertices(name, docs, imported):
    scn, _ = imported[name]
    pts = _building_points(docs[name])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    all_vertices = np.vstack([p.vertices for b in scn.buildings for p in b.parts])
    assert np.array_equal(scn.workspace.min, np.zeros(3))
    assert scn.workspace.size[:2] == pytest.approx(hi[:2] - lo[:2], abs=1e-6)
    assert all_vertices[:, :2].min(axis=0) == pytest.approx([0.0, 0.0], abs=1e-9)
    assert all_vertices[:, 2].min() == 0.0
    assert max(b.height for b in scn.buildings) == pytest.approx(hi[2] - lo[2], abs=1e-6)
    assert scn.provenance.family == "cityjson"
    assert scn.provenance.source == shipped_city(name).name
    assert scn.provenance.origin == pytest.approx(tuple(lo), abs=1e-9)
    assert (scn.provenance.scale_h, scn.provenance.scale_v) == (1.0, 1.0)


def test_delft_numbers(docs, imported):
    scn, _ = imported["delft"]
    # The buildings span 230.6 m x 167.4 m and at most 8.91 m (NAP -0.34 m to 8.57 m). The
    # 524 m x 328 m x 17 m of the README are the file's metadata extent of all objects: the
    # roads and land use reach further and the trees (PlantCover) reach NAP 16.8 m.
    assert scn.workspace.size[:2] == pytest.approx([230.641, 167.350], abs=1e-6)
    assert max(b.height for b in scn.buildings) == pytest.approx(8.91, abs=1e-6)
    assert scn.provenance.origin == pytest.approx((84825.872, 447456.724, -0.34), abs=1e-6)
    extent = docs["delft"]["metadata"]["geographicalExtent"]
    assert extent[3] - extent[0] == pytest.approx(524.371, abs=1e-6)
    assert extent[4] - extent[1] == pytest.approx(327.637, abs=1e-6)
    assert np.all(scn.workspace.size[:2] < [extent[3] - extent[0], extent[4] - extent[1]])
    assert all(1.0 < b.height < 10.0 for b in scn.buildings)


def test_rotterdam_and_denhaag_numbers(imported):
    rot, _ = imported["rotterdam"]
    dh, _ = imported["denhaag"]
    # Rotterdam: 15 buildings in an 80 m block plus one about 540 m away, hence the extent.
    assert rot.workspace.size[:2] == pytest.approx([548.230, 433.337], abs=1e-6)
    assert max(b.height for b in rot.buildings) == pytest.approx(18.29, abs=1e-6)
    # The Hague: 4 buildings spread along 373 m, their bases at NAP 3.45 m to 5.75 m.
    assert dh.workspace.size[:2] == pytest.approx([83.510, 372.867], abs=1e-6)
    assert max(b.height for b in dh.buildings) == pytest.approx(11.288, abs=1e-6)


def test_denhaag_buildings_are_made_of_their_parts(docs, imported):
    doc, (scn, _) = docs["denhaag"], imported["denhaag"]
    objects = doc["CityObjects"]
    origin = np.array(scn.provenance.origin)
    by_name = {b.name: b for b in scn.buildings}
    assert len(by_name) == 4
    n_from_parts = 0
    for key, obj in objects.items():
        if obj["type"] != "Building":
            continue
        children = obj.get("children", [])
        # Three buildings have no geometry of their own and 2, 3, 3 BuildingParts; the fourth
        # (GUID_3D7D60B9...) has no parts and its own LoD2 solid, so it is one hull.
        sources = children if children else [key]
        assert len(by_name[key].parts) == len(sources)
        for part, source in zip(by_name[key].parts, sources):
            pts = _object_points(doc, source) - origin
            assert part.aabb[0] == pytest.approx(pts.min(axis=0), abs=1e-9)
            assert part.aabb[1] == pytest.approx(pts.max(axis=0), abs=1e-9)
        n_from_parts += len(children)
    assert n_from_parts == sum(o["type"] == "BuildingPart" for o in objects.values()) == 8
    assert sorted(len(b.parts) for b in scn.buildings) == [1, 2, 3, 3]


def test_default_altitude_lets_some_buildings_rise_above(imported):
    for name in CITIES:
        scn, _ = imported[name]
        tops = np.array([b.height for b in scn.buildings])
        assert scn.workspace.z_min == 3.0
        assert scn.workspace.z_max >= 6.0
        assert np.any(tops > scn.workspace.z_max)
        assert scn.workspace.max[2] >= max(tops.max(), scn.workspace.z_max)


# --- crop ----------------------------------------------------------------------------------


def test_crop_keeps_the_buildings_that_meet_it(docs, imported):
    doc = docs["delft"]
    ox, oy, _ = imported["delft"][0].provenance.origin
    rect = (ox + 60.0, oy + 40.0, ox + 150.0, oy + 110.0)
    expected = set()
    for key, obj in doc["CityObjects"].items():
        if obj["type"] == "Building":
            pts = _object_points(doc, key)
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            if lo[0] <= rect[2] and hi[0] >= rect[0] and lo[1] <= rect[3] and hi[1] >= rect[1]:
                expected.add(key)
    scn = import_cityjson(shipped_city("delft"), crop=rect)
    assert 0 < len(expected) < 160
    assert {b.name for b in scn.buildings} == expected
    assert np.array_equal(scn.workspace.min, np.zeros(3))
    assert scn.workspace.size[:2] == pytest.approx([90.0, 70.0], abs=1e-6)
    assert scn.provenance.origin[:2] == pytest.approx(rect[:2], abs=1e-9)
    assert min(p.vertices[:, 2].min() for b in scn.buildings for p in b.parts) == 0.0


@pytest.mark.parametrize("crop", [
    (10.0, 0.0, 10.0, 5.0),  # xmin == xmax
    (0.0, 5.0, 10.0, 1.0),  # ymin > ymax
    (0.0, 0.0, 10.0),  # three numbers
    (0.0, 0.0, 10.0, float("nan")),
    (0.0, 0.0, 10.0, 10.0),  # far from Delft: keeps no building
])
def test_bad_crop_raises(crop):
    with pytest.raises(ScenarioError) as err:
        import_cityjson(shipped_city("delft"), crop=crop)
    assert err.value.field == "crop"


# --- endpoints -----------------------------------------------------------------------------


def test_given_endpoints_are_used_and_checked(imported):
    scn, _ = imported["delft"]
    inside = scn.buildings[0].parts[0].vertices.mean(axis=0)  # a hull's centroid is inside it
    assert scn.buildings[0].contains(inside)
    g, t = scn.gateway + [0.0, 0.0, 1.0], scn.target
    given = import_cityjson(shipped_city("delft"), gateway=g, target=t)
    assert np.array_equal(given.gateway, g) and np.array_equal(given.target, t)
    for field, kwargs in (("gateway", {"gateway": inside, "target": t}),
                          ("target", {"gateway": g, "target": inside}),
                          ("target", {"gateway": g})):
        with pytest.raises(ScenarioError) as err:
            import_cityjson(shipped_city("delft"), **kwargs)
        assert err.value.field == field


@pytest.mark.parametrize("name", CITIES)
def test_automatic_endpoints_are_clear_and_reachable(name, imported):
    scn, _ = imported[name]
    ws = scn.workspace
    u = int(np.argmax(ws.size[:2]))
    sep = min(0.8 * ws.size[u], 0.6 * (scn.relays + 1) * scn.r_max)
    assert scn.target[u] - scn.gateway[u] == pytest.approx(sep, abs=1e-9)  # along the longer axis
    assert abs(scn.target[1 - u] - scn.gateway[1 - u]) <= sep / 2 + 1e-9  # nudged sideways
    assert scn.gateway[2] == ws.z_min
    assert scn.target[2] == pytest.approx((ws.z_min + ws.z_max) / 2)
    for point in (scn.gateway, scn.target):
        assert ws.contains(point)
        assert not any(b.contains(point, tol=-scn.d_safe) for b in scn.buildings)  # d_safe clear
    # Each city has an admissible pair whose straight line meets a building, and it is taken.
    assert not evaluate(scn, straight_chain(scn)).hop_los.all()
    again = import_cityjson(shipped_city(name))
    assert again == scn  # deterministic


def test_verifier_on_delft_and_round_trip(imported, tmp_path):
    scn, _ = imported["delft"]
    m = evaluate(scn, straight_chain(scn))
    assert m.hop_los.shape == (scn.relays + 1,)
    assert m.hop_los.dtype == bool
    assert not m.hop_los.all()  # the automatic pair is chosen with a blocked straight line
    assert not m.feasible
    back = load_scenario(save_scenario(scn, tmp_path / "delft.json"))
    assert back == scn


@pytest.mark.parametrize("name", ("rotterdam", "denhaag"))
def test_round_trip_other_cities(name, imported, tmp_path):
    scn, _ = imported[name]
    assert load_scenario(save_scenario(scn, tmp_path / f"{name}.json")) == scn


def test_altitude_option(imported):
    scn = import_cityjson(shipped_city("denhaag"), altitude=(5.0, 9.0))
    assert (scn.workspace.z_min, scn.workspace.z_max) == (5.0, 9.0)
    assert scn.gateway[2] == 5.0
    for bad in ((9.0, 5.0), (-1.0, 5.0), (5.0,)):
        with pytest.raises(ScenarioError) as err:
            import_cityjson(shipped_city("denhaag"), altitude=bad)
        assert err.value.field == "altitude"


# --- synthetic files: versions, geometry types, LoD choice, degenerate geometry ---------------


def _box(lo, hi, first: int):
    """The 8 corners of a box and its 6 faces as rings of vertex indices (from ``first``)."""
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    corners = [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
               [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]
    faces = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    return corners, [[[first + i for i in f]] for f in faces]  # surfaces of one ring each


def _nest(surfaces, kind: str):
    return {"MultiSurface": surfaces, "CompositeSurface": surfaces, "Solid": [surfaces],
            "MultiSolid": [[surfaces]], "CompositeSolid": [[surfaces]]}[kind]


def _two_box_city(version="1.0", kind="Solid", lod=1):
    """Box A [1000,1010]x[2000,2010]x[5,15], box B [1030,1040]x[2010,2020]x[4,10] (RD-like,
    no transform), and a road further west that must be ignored."""
    a_pts, a_faces = _box((1000.0, 2000.0, 5.0), (1010.0, 2010.0, 15.0), 0)
    b_pts, b_faces = _box((1030.0, 2010.0, 4.0), (1040.0, 2020.0, 10.0), 8)
    road = [[900.0, 1900.0, 0.0], [950.0, 1900.0, 0.0], [950.0, 1950.0, 0.0]]
    return {
        "type": "CityJSON",
        "version": version,
        "metadata": {"referenceSystem": "urn:ogc:def:crs:EPSG::7415"},
        "CityObjects": {
            "A": {"type": "Building", "geometry": [{"type": kind, "lod": lod, "boundaries": _nest(a_faces, kind)}]},
            "B": {"type": "Building", "geometry": [{"type": kind, "lod": lod, "boundaries": _nest(b_faces, kind)}]},
            "road": {"type": "Road", "geometry": [{"type": "MultiSurface", "lod": 1, "boundaries": [[[16, 17, 18]]]}]},
        },
        "vertices": a_pts + b_pts + road,
    }


def _write(tmp_path, doc, name="city.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


def test_cityjson_1_0_without_transform(tmp_path):
    scn = import_cityjson(_write(tmp_path, _two_box_city()))
    assert [b.name for b in scn.buildings] == ["A", "B"]
    assert scn.provenance.origin == (1000.0, 2000.0, 4.0)
    a, b = scn.buildings
    assert np.array_equal(a.aabb[0], [0.0, 0.0, 1.0]) and np.array_equal(a.aabb[1], [10.0, 10.0, 11.0])
    assert np.array_equal(b.aabb[0], [30.0, 10.0, 0.0]) and np.array_equal(b.aabb[1], [40.0, 20.0, 6.0])
    assert len(a.parts[0].vertices) == 8 and len(b.parts[0].vertices) == 8
    assert np.array_equal(scn.workspace.min, np.zeros(3))
    assert np.array_equal(scn.workspace.max[:2], [40.0, 20.0])
    for point in (scn.gateway, scn.target):
        assert not any(bld.contains(point, tol=-scn.d_safe) for bld in scn.buildings)


@pytest.mark.parametrize("kind", ["MultiSurface", "CompositeSurface", "Solid", "MultiSolid", "CompositeSolid"])
@pytest.mark.parametrize("version", ["1.0", "1.1", "2.0"])
def test_every_geometry_type_and_version(tmp_path, kind, version):
    lod = 1 if version == "1.0" else "1"
    scn = import_cityjson(_write(tmp_path, _two_box_city(version, kind, lod)))
    assert [b.name for b in scn.buildings] == ["A", "B"]
    assert np.array_equal(scn.buildings[1].aabb[1], [40.0, 20.0, 6.0])


def test_transform_is_applied(tmp_path):
    doc = _two_box_city("2.0")
    doc["transform"] = {"scale": [0.5, 0.5, 0.25], "translate": [100.0, 200.0, 1.0]}
    scn = import_cityjson(_write(tmp_path, doc))
    assert scn.provenance.origin == (100.0 + 0.5 * 1000, 200.0 + 0.5 * 2000, 1.0 + 0.25 * 4)
    assert np.array_equal(scn.buildings[1].aabb[1], [20.0, 10.0, 1.5])


def test_highest_or_requested_lod(tmp_path):
    doc = _two_box_city("2.0", lod="1.2")
    tall_pts, tall_faces = _box((1030.0, 2010.0, 4.0), (1040.0, 2020.0, 30.0), len(doc["vertices"]))
    doc["vertices"] += tall_pts
    doc["CityObjects"]["B"]["geometry"].insert(0, {"type": "MultiSurface", "lod": "2.2", "boundaries": tall_faces})
    path = _write(tmp_path, doc)
    assert import_cityjson(path).buildings[1].height == 26.0
    assert import_cityjson(path, lod="1.2").buildings[1].height == 6.0
    assert import_cityjson(path, lod=1.2).buildings[1].height == 6.0
    assert import_cityjson(path, lod="3").buildings[1].height == 26.0  # absent: the highest
    with pytest.raises(ScenarioError) as err:
        import_cityjson(path, lod="high")
    assert err.value.field == "lod"


def test_degenerate_and_empty_buildings_are_skipped_with_a_warning(tmp_path):
    doc = _two_box_city("2.0", lod="1")
    n = len(doc["vertices"])
    doc["vertices"] += [[1020.0, 2000.0, 5.0], [1025.0, 2000.0, 5.0], [1025.0, 2005.0, 5.0], [1020.0, 2005.0, 5.0]]
    doc["CityObjects"]["flat"] = {"type": "Building", "geometry": [
        {"type": "MultiSurface", "lod": "2", "boundaries": [[[n, n + 1, n + 2, n + 3]]]}]}
    doc["CityObjects"]["empty"] = {"type": "Building", "geometry": []}
    with pytest.warns(CityJSONWarning, match=r"skipped 2 .*'empty'.*'flat'|skipped 2 .*'flat'.*'empty'"):
        scn = import_cityjson(_write(tmp_path, doc))
    assert [b.name for b in scn.buildings] == ["A", "B"]


def test_parts_found_through_parents_only(tmp_path):
    doc = _two_box_city("1.1", lod="1")
    objects = doc["CityObjects"]
    objects["A"]["type"] = objects["B"]["type"] = "BuildingPart"
    objects["A"]["parents"] = objects["B"]["parents"] = ["house"]
    objects["house"] = {"type": "Building"}  # lists no children; the parts name it
    scn = import_cityjson(_write(tmp_path, doc))
    assert [b.name for b in scn.buildings] == ["house"]
    assert len(scn.buildings[0].parts) == 2


# --- bad files -----------------------------------------------------------------------------


@pytest.mark.parametrize("text, field", [
    ("this is not JSON {", "file"),
    ("[1, 2, 3]", "file"),
    ('{"type": "FeatureCollection", "features": []}', "type"),
    ('{"type": "CityJSONFeature", "version": "2.0", "CityObjects": {}, "vertices": []}', "type"),
    ('{"type": "CityJSON", "version": "3.0", "CityObjects": {}, "vertices": []}', "version"),
    ('{"type": "CityJSON", "CityObjects": {}, "vertices": []}', "version"),
    ('{"type": "CityJSON", "version": "2.0", "vertices": [[0, 0, 0]]}', "CityObjects"),
    ('{"type": "CityJSON", "version": "2.0", "CityObjects": {}}', "vertices"),
    ('{"type": "CityJSON", "version": "2.0", "CityObjects": {"a": 1}, "vertices": [[0, 0, 0]]}', "CityObjects"),
    ('{"type": "CityJSON", "version": "2.0", "CityObjects": {}, "vertices": [[0, 0]]}', "vertices"),
    ('{"type": "CityJSON", "version": "2.0", "CityObjects": {}, "vertices": [[0, 0, 0]]}', "CityObjects"),
])
def test_bad_files_raise(tmp_path, text, field):
    path = tmp_path / "bad.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        import_cityjson(path)
    assert err.value.field == field


def test_only_non_buildings_and_bad_indices(tmp_path):
    doc = _two_box_city("2.0", lod="1")
    objects = doc["CityObjects"]
    objects["A"]["type"] = objects["B"]["type"] = "PlantCover"
    with pytest.raises(ScenarioError) as err:
        import_cityjson(_write(tmp_path, doc))
    assert err.value.field == "CityObjects"
    doc = _two_box_city("2.0", lod="1")
    doc["CityObjects"]["A"]["geometry"][0]["boundaries"][0][0][0][0] = 999
    with pytest.raises(ScenarioError) as err:
        import_cityjson(_write(tmp_path, doc))
    assert err.value.field == "CityObjects.A.geometry"
    doc = _two_box_city("2.0", kind="MultiSurface", lod="1")
    doc["CityObjects"]["A"]["geometry"][0]["type"] = "Solid"  # one nesting level short
    with pytest.raises(ScenarioError) as err:
        import_cityjson(_write(tmp_path, doc))
    assert err.value.field == "CityObjects.A.geometry"


def test_no_admissible_endpoints_raises(tmp_path):
    doc = _two_box_city("2.0", lod="1")
    del doc["CityObjects"]["B"]  # box A alone fills the whole workspace at relay altitudes
    with pytest.raises(ScenarioError) as err:
        import_cityjson(_write(tmp_path, doc))
    assert err.value.field == "gateway"
    scn = import_cityjson(_write(tmp_path, doc), altitude=(12.0, 14.0))  # above the roof: fine
    assert scn.gateway[2] == 12.0


# --- CityJSONSeq: a header line, then one CityJSONFeature per line -----------------------------


def _as_sequence(doc: dict) -> list[dict]:
    """A CityJSON document as a CityJSONSeq stream: each root city object with its descendants
    as one feature, the vertices each uses renumbered from 0 in that feature."""
    objects, verts = doc["CityObjects"], doc["vertices"]
    header = {k: v for k, v in doc.items() if k not in ("CityObjects", "vertices")}
    lines = [{**header, "CityObjects": {}, "vertices": []}]
    for root, obj in objects.items():
        if obj.get("parents"):
            continue
        keys, stack = [], [root]
        while stack:
            key = stack.pop()
            keys.append(key)
            stack += [c for c in objects[key].get("children") or [] if c in objects]
        index: dict[int, int] = {}

        def renumber(b):
            return [renumber(x) for x in b] if isinstance(b, list) else index.setdefault(b, len(index))

        feature_objects = {}
        for key in keys:
            o = dict(objects[key])
            o["geometry"] = [{**g, "boundaries": renumber(g["boundaries"])} for g in o.get("geometry") or []]
            feature_objects[key] = o
        order = sorted(index, key=index.get)
        lines.append({"type": "CityJSONFeature", "id": root, "CityObjects": feature_objects,
                      "vertices": [verts[i] for i in order]})
    return lines


@pytest.mark.parametrize("name", ["delft", "denhaag"])
def test_a_cityjsonseq_stream_imports_as_its_document(name, tmp_path):
    doc = json.loads(shipped_city(name).read_text())
    stream = tmp_path / f"{name}.city.jsonl"
    stream.write_text("\n".join(json.dumps(line) for line in _as_sequence(doc)) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CityJSONWarning)
        from_doc, from_stream = import_cityjson(shipped_city(name)), import_cityjson(stream)
    assert len(from_stream.buildings) == len(from_doc.buildings) > 0
    assert from_stream.obstacles.aabb_min.tolist() == from_doc.obstacles.aabb_min.tolist()
    assert from_stream.obstacles.aabb_max.tolist() == from_doc.obstacles.aabb_max.tolist()
    assert np.array_equal(from_stream.gateway, from_doc.gateway) and np.array_equal(from_stream.target, from_doc.target)


def test_a_cityjsonseq_stream_with_a_bad_line_names_it(tmp_path):
    doc = json.loads(shipped_city("delft").read_text())
    lines = [json.dumps(line) for line in _as_sequence(doc)[:3]] + ["{not json", json.dumps({"type": "Other"})]
    stream = tmp_path / "bad.jsonl"
    stream.write_text("\n".join(lines[:4]) + "\n")
    with pytest.raises(ScenarioError, match="line 4 is not valid JSON"):
        import_cityjson(stream)
    stream.write_text("\n".join(lines[:3] + lines[4:]) + "\n")
    with pytest.raises(ScenarioError, match="line 4") as err:
        import_cityjson(stream)
    assert "CityJSONFeature" in str(err.value)


def _same_but_source(a, b) -> bool:
    """Equal scenarios, but for the file name in their provenance."""
    import dataclasses

    return a == dataclasses.replace(b, provenance=dataclasses.replace(b.provenance, source=a.provenance.source))


def test_a_stream_crops_as_it_reads_to_the_documents_crop(docs, imported, tmp_path):
    stream = tmp_path / "delft.city.jsonl"
    stream.write_text("\n".join(json.dumps(line) for line in _as_sequence(docs["delft"])) + "\n")
    ox, oy, _ = imported["delft"][0].provenance.origin
    rect = (ox + 60.0, oy + 40.0, ox + 150.0, oy + 110.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CityJSONWarning)
        from_doc, from_stream = import_cityjson(shipped_city("delft"), crop=rect), import_cityjson(stream, crop=rect)
    assert 0 < len(from_stream.buildings) < 160
    assert [b.name for b in from_stream.buildings] == [b.name for b in from_doc.buildings]
    assert _same_but_source(from_stream, from_doc)
    far = (ox - 500.0, oy - 500.0, ox - 400.0, oy - 400.0)
    with pytest.raises(ScenarioError) as err:
        import_cityjson(stream, crop=far)
    assert err.value.field == "crop"


def test_a_bad_feature_names_the_file_line_and_field(docs, tmp_path):
    lines = _as_sequence(docs["delft"])[:4]
    key = next(k for k, o in lines[2]["CityObjects"].items() if o.get("geometry"))
    lines[2]["CityObjects"][key]["geometry"][0]["boundaries"] = [[[[10_000]]]]
    stream = tmp_path / "bad.jsonl"
    stream.write_text("\n".join(json.dumps(line) for line in lines) + "\n")
    with pytest.raises(ScenarioError) as err:
        import_cityjson(stream)
    assert err.value.field == f"bad.jsonl line 3.CityObjects.{key}.geometry"
    lines = _as_sequence(docs["delft"])[:3]
    lines[1]["vertices"][0] = [1, "2", 3]
    stream.write_text("\n".join(json.dumps(line) for line in lines) + "\n")
    with pytest.raises(ScenarioError) as err:
        import_cityjson(stream)
    assert err.value.field == "bad.jsonl line 2.vertices"


# --- tiled copies: a big real city built at test time ----------------------------------------------


@pytest.fixture(scope="module")
def tiled(tmp_path_factory) -> dict:
    from arm2air_opt.cities._tile import tile_cityjson

    folder = tmp_path_factory.mktemp("tiles")
    return {ext: tile_cityjson(shipped_city("rotterdam"), folder / f"r.{ext}", nx=3, ny=2, gap=10.0)
            for ext in ("json", "jsonl")}


def test_tiles_are_translated_copies_and_both_forms_import_alike(docs, imported, tiled):
    one = imported["rotterdam"][0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CityJSONWarning)
        doc, stream = import_cityjson(tiled["json"]), import_cityjson(tiled["jsonl"])
    assert _same_but_source(doc, stream) and len(doc.buildings) == 6 * len(one.buildings)
    assert len({b.name for b in doc.buildings}) == len(doc.buildings)
    span = one.obstacles.aabb_max[:, :2].max(axis=0) - one.obstacles.aabb_min[:, :2].min(axis=0)
    # the copy (i, j) of each building: its first copy moved by i, j steps of extent + gap
    by_name = {b.name: b for b in doc.buildings}
    for b in one.buildings:
        base = by_name[f"{b.name}@0.0"].aabb[0]
        for i, j in ((1, 0), (2, 1)):
            moved = by_name[f"{b.name}@{i}.{j}"].aabb[0] - base
            assert moved == pytest.approx([i * (span[0] + 10.0), j * (span[1] + 10.0), 0.0], abs=2e-3)
    lines = tiled["jsonl"].read_text().splitlines()
    assert json.loads(lines[0])["type"] == "CityJSON" and len(lines) == 1 + 6 * len(one.buildings)


def test_a_crop_of_tiles_keeps_exactly_the_buildings_inside(tiled):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CityJSONWarning)
        whole = import_cityjson(tiled["jsonl"])
        ox, oy, _ = whole.provenance.origin
        w, h = whole.workspace.size[:2]
        rect = (ox + 0.3 * w, oy + 0.3 * h, ox + 0.7 * w, oy + 0.6 * h)
        cropped = import_cityjson(tiled["jsonl"], crop=rect)
    lo = whole.obstacles.aabb_min + np.array([ox, oy, 0.0])  # per part, source frame
    hi = whole.obstacles.aabb_max + np.array([ox, oy, 0.0])
    owner = whole.obstacles.building_of_part
    b_lo = np.array([lo[owner == i].min(axis=0) for i in range(len(whole.buildings))])
    b_hi = np.array([hi[owner == i].max(axis=0) for i in range(len(whole.buildings))])
    meets = (b_lo[:, 0] <= rect[2]) & (b_hi[:, 0] >= rect[0]) & (b_lo[:, 1] <= rect[3]) & (b_hi[:, 1] >= rect[1])
    assert 0 < meets.sum() < len(whole.buildings)
    assert [b.name for b in cropped.buildings] == [b.name for b, m in zip(whole.buildings, meets) if m]


def test_the_endpoint_search_in_windows_finds_the_whole_grids_pair(imported, tiled):
    from arm2air_opt.cities._site import _choose_endpoints
    from arm2air_opt.scene._scenario import CLEARANCE_PER_RANGE

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CityJSONWarning)
        cities = [scn for scn, _ in imported.values()] + [import_cityjson(tiled["jsonl"], relays=r) for r in (3, 12)]
    for scn in cities:
        for relays in (2, scn.relays, 20):
            keep = max(scn.d_safe, CLEARANCE_PER_RANGE * scn.r_max)
            args = (scn.workspace, scn.obstacles, relays, scn.r_max, keep)
            whole = _choose_endpoints(*args, windows=())
            for windows in ((3, 7, 15), (1,), (2, 5)):
                found = _choose_endpoints(*args, windows=windows)
                assert np.array_equal(found[0], whole[0]) and np.array_equal(found[1], whole[1])


def test_the_quick_volume_test_never_passes_a_part_the_hull_refuses():
    from arm2air_opt import ConvexPolytope
    from arm2air_opt.cities._site import _fat_tetrahedron, spans_volume

    rng = np.random.default_rng(3)
    fat = 0
    for k in range(600):
        pts = rng.normal(size=(int(rng.integers(4, 20)), 3)) * rng.uniform(1e-6, 5, 3)
        if k % 4 == 0:
            pts[:, 2] = 0.0  # a flat roof or wall: no volume
        try:
            ConvexPolytope(pts - pts.min(axis=0))
            full = True
        except ScenarioError:
            full = False
        fat += _fat_tetrahedron(pts - pts.min(axis=0))
        assert spans_volume(pts + [85_000.0, 447_000.0, 0.0]) == full
    assert 100 < fat < 600  # both ways of the test ran
