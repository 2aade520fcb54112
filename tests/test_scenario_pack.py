"""The compact scenario file (.npz): the same scenario as the readable JSON, part for part,
its facet planes trusted only where they check out, and a ScenarioError naming the array."""

import json
import warnings

import numpy as np
import pytest
from conftest import wall_scenario

import arm2air_opt as ao
from arm2air_opt.scene._scenario_pack import FORMAT


def _mixed() -> ao.Scenario:
    return wall_scenario(buildings=(
        ao.Building.box([40.0, 30.0, 0.0], [50.0, 60.0, 20.0], "wall"),
        ao.Building((ao.ConvexPolytope([[60, 10, 0], [70, 10, 0], [65, 20, 0], [65, 15, 12]]),)),
        ao.Building((ao.Box([10, 70, 0], [20, 75, 8]), ao.ConvexPolytope(
            [[10, 75, 0], [14, 75, 0], [14, 85, 0], [10, 85, 0], [10, 75, 8], [14, 75, 8], [14, 85, 8], [10, 85, 9]]
        )), "L"),
    ))


@pytest.fixture(scope="module")
def delft():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ao.CityJSONWarning)
        return ao.import_cityjson(ao.shipped_city("delft"))


def _planes(part) -> np.ndarray:
    a, b = part.halfspaces
    rows = np.round(np.hstack([a, b[:, None]]), 9) + 0.0  # + 0.0: -0 as 0
    return rows[np.lexsort(rows.T[::-1])]


def _same_parts(a: ao.Scenario, b: ao.Scenario, *, exact: bool = True) -> None:
    """Equal scenarios (vertex for vertex) whose parts have the same facet planes: in the same
    order where ``exact`` (the compact file keeps them), else as sets (qhull run again on the
    sorted vertices may list them in another order)."""
    assert a == b
    if exact:
        assert np.array_equal(a.obstacles.a, b.obstacles.a) and np.array_equal(a.obstacles.b, b.obstacles.b)
    for pa, pb in ((p, q) for x, y in zip(a.buildings, b.buildings) for p, q in zip(x.parts, y.parts)):
        assert type(pa) is type(pb) and pa.volume == pytest.approx(pb.volume, rel=1e-12)
        assert np.allclose(_planes(pa), _planes(pb), atol=1e-8)


@pytest.mark.parametrize("make", [_mixed, lambda: ao.generate_city("downtown", 7)])
def test_round_trip_equals_the_readable_file(make, tmp_path):
    scn = make()
    packed = ao.load_scenario(ao.save_scenario(scn, tmp_path / "s.npz"))
    readable = ao.load_scenario(ao.save_scenario(scn, tmp_path / "s.json"))
    _same_parts(packed, scn)
    _same_parts(packed, readable, exact=False)
    assert ao.scenario_to_json(packed) == ao.scenario_to_json(scn)


def test_a_real_city_loads_without_qhull_and_equal(delft, tmp_path):
    packed = ao.load_scenario(ao.save_scenario(delft, tmp_path / "delft.npz"))
    polytopes = [p for b in packed.buildings for p in b.parts if isinstance(p, ao.ConvexPolytope)]
    trusted = [p for p in polytopes if "_hull" not in p.__dict__]  # qhull not run for these (yet)
    assert len(trusted) >= 0.95 * len(polytopes)
    _same_parts(packed, delft)
    with_surface = [p for p in trusted if "triangles" in p.__dict__]  # read, not computed
    assert len(with_surface) == len(trusted)
    originals = [p for b in delft.buildings for p in b.parts if isinstance(p, ao.ConvexPolytope)]
    for p, q in zip(polytopes, originals):
        assert np.array_equal(p.triangles, q.triangles)


def test_any_name_loads_by_content(tmp_path):
    scn = _mixed()
    path = ao.save_scenario(scn, tmp_path / "s.npz")
    other = tmp_path / "s.json"
    other.write_bytes(path.read_bytes())  # a compact file under a .json name is still read as one
    assert ao.load_scenario(other) == scn


def _arrays(scn, tmp_path) -> dict:
    with np.load(ao.save_scenario(scn, tmp_path / "s.npz")) as z:
        return {k: z[k] for k in z.files}


def _write(tmp_path, arrays) -> str:
    path = tmp_path / "bad.npz"
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def test_planes_that_are_not_the_hull_are_recomputed(tmp_path):
    scn = _mixed()
    arrays = _arrays(scn, tmp_path)
    for broken in (arrays["planes"][1:] * 1.0, arrays["planes"] * [1, 1, 1, 0.5]):  # a facet lost; planes moved
        bad = dict(arrays, planes=broken)
        starts = arrays["plane_start"].copy()
        if len(broken) < len(arrays["planes"]):  # the first polytope lost its first plane
            first = int(np.flatnonzero(arrays["part_kind"])[0])
            starts[first + 1:] -= 1
        bad["plane_start"] = starts
        again = ao.load_scenario(_write(tmp_path, bad))
        _same_parts(again, scn, exact=False)  # the vertices define each polytope


@pytest.mark.parametrize("change, field", [
    (lambda a: a.pop("names"), "names"),
    (lambda a: a.update(extra=np.zeros(2)), "extra"),
    (lambda a: a.update(format=np.array("other/1")), "format"),
    (lambda a: a.update(header=np.array("{not json")), "header"),
    (lambda a: a.update(vertices=a["vertices"].astype(str)), "vertices"),
    (lambda a: a.update(vertices=a["vertices"] * np.nan), "vertices"),
    (lambda a: a.update(part_building=a["part_building"][::-1].copy()), "part_building"),
    (lambda a: a.update(vertex_start=a["vertex_start"] + 1), "vertex_start"),
    (lambda a: a.update(part_kind=a["part_kind"] * 0), "buildings[1].parts[0]"),
    (lambda a: a.update(vertices=a["vertices"][[1, 0, *range(2, len(a["vertices"]))]]),
     "buildings[0].parts[0].box.max"),
])
def test_malformed_arrays_are_named(change, field, tmp_path):
    arrays = _arrays(_mixed(), tmp_path)
    change(arrays)
    with pytest.raises(ao.ScenarioError) as err:
        ao.load_scenario(_write(tmp_path, arrays))
    assert err.value.field == field


def test_a_header_error_names_the_field(tmp_path):
    arrays = _arrays(_mixed(), tmp_path)
    header = json.loads(str(arrays["header"]))
    header["relays"] = 0
    arrays["header"] = np.array(json.dumps(header))
    with pytest.raises(ao.ScenarioError) as err:
        ao.load_scenario(_write(tmp_path, arrays))
    assert err.value.field == "relays"
    assert str(_arrays(_mixed(), tmp_path)["format"]) == FORMAT


def test_a_broken_archive_names_the_file(tmp_path):
    path = tmp_path / "s.npz"
    path.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ao.ScenarioError) as err:
        ao.load_scenario(path)
    assert err.value.field == "file" and "s.npz" in str(err.value)


def _surface_area(part) -> float:
    tri = part.triangles
    return 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


@pytest.mark.parametrize("damage", ["flip", "drop", "repeat", "off"])
def test_triangles_that_are_not_the_surface_are_recomputed(damage, tmp_path):
    scn = _mixed()
    arrays = _arrays(scn, tmp_path)
    tri, starts = arrays["triangles"].copy(), arrays["tri_start"].copy()
    if damage == "flip":  # one triangle facing in
        tri[0] = tri[0][[0, 2, 1]]
    elif damage == "repeat":  # one triangle twice, another gone
        tri[1] = tri[0]
    elif damage == "off":  # a corner moved to another vertex: off its facet
        tri[0, 0] = (tri[0, 0] + 1) % 4
    else:  # a triangle missing
        tri = tri[1:]
        starts[1:] = np.maximum(starts[1:] - 1, 0)
    again = ao.load_scenario(_write(tmp_path, dict(arrays, triangles=tri, tri_start=starts)))
    first = next(p for b in again.buildings for p in b.parts if isinstance(p, ao.ConvexPolytope))
    assert "triangles" not in first.__dict__  # not trusted: qhull when asked for
    original = next(p for b in scn.buildings for p in b.parts if isinstance(p, ao.ConvexPolytope))
    assert _surface_area(first) == pytest.approx(_surface_area(original), rel=1e-12)


def test_random_polytopes_round_trip_with_their_planes_and_surfaces(tmp_path):
    rng = np.random.default_rng(5)
    parts = []
    for k in range(60):
        n = int(rng.integers(4, 30))
        if k % 3 == 0:  # prisms: coplanar tops and sides, as real buildings have
            base = rng.uniform(0, 6, (n // 2 + 3, 2))
            pts = np.vstack([np.c_[base, np.zeros(len(base))], np.c_[base, np.full(len(base), rng.uniform(2, 9))]])
        else:
            pts = rng.normal(size=(n, 3)) * rng.uniform(0.5, 4, 3)
        parts.append(ao.ConvexPolytope(pts + [10.0 * (k % 8) + 5, 10.0 * (k // 8) + 5, 2.0 * (k % 3 != 0) + 5]))
    scn = wall_scenario(buildings=tuple(ao.Building((p,), f"p{k}") for k, p in enumerate(parts)),
                        gateway=[1.0, 1.0, 3.0], target=[89.0, 89.0, 5.0])
    packed = ao.load_scenario(ao.save_scenario(scn, tmp_path / "r.npz"))
    loaded = [p for b in packed.buildings for p in b.parts]
    assert sum("triangles" in p.__dict__ for p in loaded) >= 0.9 * len(loaded)  # trusted, not recomputed
    _same_parts(packed, scn)
    for p, q in zip(loaded, parts):
        assert np.array_equal(p.triangles, q.triangles)
