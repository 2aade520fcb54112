"""Scenario files: exact round trip, and a clear ScenarioError for every kind of bad input."""

import copy
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import arm2air_opt as ao
from conftest import json_paths, wall_scenario


def _valid_dict() -> dict:
    scn = wall_scenario(buildings=(
        ao.Building.box([40.0, 30.0, 0.0], [50.0, 60.0, 20.0], "wall"),
        ao.Building((ao.ConvexPolytope([[60, 10, 0], [70, 10, 0], [65, 20, 0], [65, 15, 12]]),)),
        ao.Building((ao.Box([10, 70, 0], [20, 75, 8]), ao.Box([10, 75, 0], [14, 85, 8])), "L"),
    ))
    return ao.scenario_to_dict(scn)


def test_round_trip_is_exact(tmp_path):
    scn = ao.generate_city("downtown", 7)
    path = ao.save_scenario(scn, tmp_path / "s.json")
    again = ao.load_scenario(path)
    assert again == scn
    assert ao.scenario_to_json(again) == path.read_text()
    mixed = ao.scenario_from_dict(_valid_dict())
    assert ao.scenario_from_dict(json.loads(ao.scenario_to_json(mixed))) == mixed


def test_file_keeps_the_documented_keys():
    d = _valid_dict()
    for key in ("gateway", "target", "relays", "workspace", "altitude", "r_max", "d_safe", "channel",
                "buildings", "provenance"):
        assert key in d
    assert set(d["workspace"]) == {"min", "max"}
    assert set(d["channel"]) == {"bandwidth_hz", "pathloss_exponent", "tx_power_w", "noise_w", "interference_w",
                                 "min_rate_bps", "packet_bits", "proc_delay_s", "eps_c_bps"}
    assert "box" in d["buildings"][0] and "vertices" in d["buildings"][1] and "parts" in d["buildings"][2]


def test_hull_keeps_only_hull_vertices():
    interior = [[0, 0, 0], [4, 0, 0], [0, 4, 0], [0, 0, 4], [0.5, 0.5, 0.5]]
    poly = ao.ConvexPolytope(interior)
    assert len(poly.vertices) == 4
    assert ao.ConvexPolytope(poly.vertices) == poly


def test_a_file_that_is_not_json(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{ this is not json")
    with pytest.raises(ao.ScenarioError) as err:
        ao.load_scenario(path)
    assert err.value.field == "file"


TOP_LEVEL_KEYS = frozenset(_valid_dict())


# Each mutation makes a valid scenario invalid; `field` is the error's expected field.
def _set(path, value):
    def apply(d):
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return apply


def _delete(path):
    def apply(d):
        node = d
        for key in path[:-1]:
            node = node[key]
        del node[path[-1]]
    return apply


NOT_A_NUMBER = st.sampled_from([float("nan"), float("inf"), float("-inf"), "3", None, [1.0], {"x": 1}, True])

MUTATIONS = [
    # strategies of (mutate, expected field prefix), or of ((mutate, field), None)
    st.tuples(NOT_A_NUMBER.map(lambda v: _set(["r_max"], v)), st.just("r_max")),
    st.tuples(st.floats(max_value=0.0, allow_nan=False).map(lambda v: _set(["r_max"], v)), st.just("r_max")),
    st.tuples(st.floats(max_value=-1e-9, allow_nan=False).map(lambda v: _set(["d_safe"], v)), st.just("d_safe")),
    st.tuples(NOT_A_NUMBER.map(lambda v: _set(["d_safe"], v)), st.just("d_safe")),
    st.tuples(st.integers(max_value=0).map(lambda v: _set(["relays"], v)), st.just("relays")),
    st.tuples(st.sampled_from([2.5, "7", None, 7.0, True]).map(lambda v: _set(["relays"], v)), st.just("relays")),
    st.tuples(st.sampled_from(["gateway", "target"]).flatmap(
        lambda k: st.sampled_from([[1.0, 2.0], [1, 2, 3, 4], [1, "a", 3], [float("nan"), 1, 1], 5, None, [[1, 2, 3]]])
        .map(lambda v, k=k: (_set([k], v), k))), st.just(None)),
    st.tuples(st.sampled_from(["gateway", "target"]).map(lambda k: (_set([k], [45.0, 45.0, 5.0]), k)),
              st.just(None)),  # inside the wall
    st.tuples(st.sampled_from(["gateway", "target"]).map(lambda k: (_set([k], [-5.0, 45.0, 5.0]), k)),
              st.just(None)),  # outside the workspace
    st.tuples(st.just(_set(["workspace", "max"], [0.0, 90.0, 16.0])), st.just("workspace.max")),
    st.tuples(st.just(_set(["workspace", "min"], [0.0, 0.0, float("nan")])), st.just("workspace.min")),
    st.tuples(st.sampled_from([[8.0, 4.0], [4.0, 4.0], [3.0, 30.0], [-1.0, 5.0], [3.0], "low", None])
              .map(lambda v: _set(["altitude"], v)), st.just("altitude")),
    st.tuples(st.sampled_from(["bandwidth_hz", "pathloss_exponent", "tx_power_w", "packet_bits", "eps_c_bps"])
              .flatmap(lambda k: st.sampled_from([0.0, -1.0, float("nan"), "x", None])
                       .map(lambda v, k=k: (_set(["channel", k], v), "channel." + k))), st.just(None)),
    st.tuples(st.sampled_from(["noise_w", "interference_w", "proc_delay_s", "min_rate_bps"])
              .map(lambda k: (_set(["channel", k], -1.0), "channel." + k)), st.just(None)),
    st.tuples(st.just(_delete(["channel", "noise_w"])), st.just("channel.noise_w")),
    st.tuples(st.just(_set(["channel", "gain_db"], 3.0)), st.just("channel.gain_db")),
    st.tuples(st.sampled_from(["gateway", "r_max", "buildings", "channel", "workspace"]).map(
        lambda k: (_delete([k]), k)), st.just(None)),
    st.tuples(st.text(min_size=1).filter(lambda k: k not in TOP_LEVEL_KEYS).map(
        lambda k: (_set([k], 1), k)), st.just(None)),
    st.tuples(st.just(_set(["buildings"], {"box": 1})), st.just("buildings")),
    st.tuples(st.sampled_from([1, "box", None, []]).map(lambda v: _set(["buildings", 0], v)), st.just("buildings[0]")),
    st.tuples(st.just(_set(["buildings", 0, "box", "max"], [40.0, 60.0, 20.0])), st.just("buildings[0].box.max")),
    st.tuples(st.just(_set(["buildings", 0, "box", "min"], [40.0, 30.0])), st.just("buildings[0].box.min")),
    st.tuples(st.just(_set(["buildings", 1, "vertices"], [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])),
              st.just("buildings[1].vertices")),  # flat
    st.tuples(st.just(_set(["buildings", 1, "vertices"], [[0, 0, 0], [1, 0, 0], [0, 1, 0]])),
              st.just("buildings[1].vertices")),  # too few
    st.tuples(st.just(_set(["buildings", 1, "vertices"], [])), st.just("buildings[1].vertices")),
    st.tuples(st.just(_set(["buildings", 0, "vertices"], [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])),
              st.just("buildings[0]")),  # both box and vertices
    st.tuples(st.just(_set(["buildings", 2, "parts"], [])), st.just("buildings[2].parts")),
    st.tuples(st.just(_set(["buildings", 2, "parts", 1, "box", "max"], [14.0, 85.0, float("inf")])),
              st.just("buildings[2].parts[1].box.max")),
    st.tuples(st.just(_set(["buildings", 0, "height"], 3)), st.just("buildings[0].height")),
    st.tuples(st.just(_set(["buildings", 0, "name"], 7)), st.just("buildings[0].name")),
    st.tuples(st.just(_set(["provenance", "seed"], -1)), st.just("provenance.seed")),
    st.tuples(st.just(_set(["provenance", "scale_h"], 0)), st.just("provenance.scale_h")),
    st.tuples(st.just(_set(["provenance", "colour"], "red")), st.just("provenance.colour")),
    st.tuples(st.just(_set(["format"], "other/9")), st.just("format")),
]


def _normalise(mutation, field):
    """Strategies above yield (apply, field) or ((apply, field), None)."""
    if field is None:
        mutation, field = mutation
    return mutation, field


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(*MUTATIONS))
def test_malformed_scenarios_get_a_scenario_error_naming_the_field(case):
    mutate, field = _normalise(*case)
    data = copy.deepcopy(_valid_dict())
    mutate(data)
    with pytest.raises(ao.ScenarioError) as err:
        ao.scenario_from_dict(data)
    assert err.value.field.startswith(field), (err.value.field, field)
    assert field in str(err.value)


@pytest.mark.parametrize("data", [[], "scenario", 3, None])
def test_top_level_must_be_an_object(data):
    with pytest.raises(ao.ScenarioError) as err:
        ao.scenario_from_dict(data)
    assert err.value.field == "scenario"


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=4), children, max_size=3),
    max_leaves=8,
)


ALL_PATHS = [p for p in json_paths(_valid_dict()) if p]


def _field(path) -> str:
    """The error-field spelling of a path: ("buildings", 0, "box", "min") -> buildings[0].box.min."""
    out = ""
    for key in path:
        out += f"[{key}]" if isinstance(key, int) else ("." if out else "") + str(key)
    return out


# A change to the geometry can put an endpoint inside a building or outside the workspace:
# the error then names the endpoint, not the changed key.
_MOVES_ENDPOINTS = {"buildings", "workspace", "altitude", "clearance_m", "r_max"}
# Fields that bound each other: the altitude band must lie within the workspace heights, so a
# change to either can be refused by the check that names the other (the message gives both).
_BOUND_EACH_OTHER = {("workspace", "altitude"), ("altitude", "workspace")}


def _names_the_change(path, named: str) -> bool:
    """Does an error naming ``named`` point at the change at ``path``? The changed key, a key
    inside or above it, a sibling of the same object (a box's max when its min changed), a
    field the changed one bounds, or an endpoint that changed geometry now conflicts with."""
    changed = _field(path)
    if named.startswith(changed) or changed.startswith(named):
        return True
    keys = list(path)
    while keys and isinstance(keys[-1], int):
        keys.pop()
    owner = _field(keys[:-1])
    if owner and named.startswith(owner + "."):
        return True
    if (path[0], named.split(".")[0].split("[")[0]) in _BOUND_EACH_OTHER:
        return True
    return named in ("gateway", "target") and path[0] in _MOVES_ENDPOINTS


@pytest.mark.filterwarnings("ignore::arm2air_opt.RangeWarning")  # a valid r_max beyond the channel's range
@settings(max_examples=400, deadline=None)
@given(st.sampled_from(ALL_PATHS), JSON_VALUES)
def test_any_json_anywhere_is_kept_or_refused_where_it_was_written(path, value):
    data = copy.deepcopy(_valid_dict())
    _set(list(path), value)(data)
    try:
        scn = ao.scenario_from_dict(data)
    except ao.ScenarioError as err:
        assert _names_the_change(path, err.field), (_field(path), err.field, str(err))
        assert err.field in str(err)
        return
    # accepted: the value is in the scenario where it was written (hull vertices are
    # re-derived, and null or an object takes defaults: those are checked by the round trip alone)
    again = ao.scenario_to_dict(scn)
    if "vertices" not in path and value is not None and not isinstance(value, dict):
        node = again
        for key in path:
            node = node[key]
        assert node == value, (path, value, node)
    assert ao.scenario_from_dict(again) == scn


def test_scenario_validation_without_files():
    with pytest.raises(ao.ScenarioError, match="relays"):
        wall_scenario(relays=0)
    with pytest.raises(ao.ScenarioError, match="gateway.*inside building 0 \\(wall\\)"):
        wall_scenario(gateway=np.array([45.0, 45.0, 5.0]))
    with pytest.raises(ao.ScenarioError, match="altitude"):
        ao.Workspace([0, 0, 0], [1, 1, 1], 0.5, 0.5)


def test_replace_makes_a_validated_copy(wall):
    import dataclasses

    assert dataclasses.replace(wall, relays=5).relays == 5
    with pytest.raises(ao.ScenarioError, match="r_max"):
        dataclasses.replace(wall, r_max=-1.0)
