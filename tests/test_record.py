"""The typed record of a solve: fields set by the stages that ran, a JSON round trip that keeps
files of the former dict readable, and the former dict's keys for one release."""

import json
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import arm2air_opt as ao


@pytest.fixture(scope="module")
def solved():
    scn = ao.generate_city("downtown", 7)
    return scn, ao.solve(scn, warm_start=ao.straight_chain(scn)[1:-1], rng=0)


def test_a_solve_fills_the_typed_fields(solved):
    scn, res = solved
    rec = res.solver
    assert isinstance(rec, ao.SolveRecord)
    assert rec.nlp_solves >= 1 and rec.nlp_iterations >= rec.nlp_solves and len(rec.nlp_status) == rec.nlp_solves
    assert rec.topology_search in (True, False) and isinstance(rec.winner, str)
    assert rec.corridor_kind in ("boxes", "iris") and rec.regions >= 1
    assert isinstance(rec.gate, ao.GateRecord) and isinstance(rec.bounds, ao.BoundsRecord)
    # the straight-line bound is the gateway-target span over the hop count
    span = float(np.linalg.norm(scn.target - scn.gateway))
    assert rec.bounds.straight_line_m == pytest.approx(span / scn.n_hops)
    assert rec.bounds.gap_to_straight_line_bound == pytest.approx(res.metrics.d_max_m / rec.bounds.straight_line_m - 1)
    assert rec.method_stats == {}


def test_each_bound_names_the_model_it_holds_for():
    rec = ao.BoundsRecord(10.0, 11.0, 12.0, None, 0.99, 0.2, 0.1)
    assert rec.holding_for("verifier") == {"straight_line": 10.0, "detour": 11.0}
    assert rec.holding_for("corridor") == {"region_graph": 12.0}
    assert set(ao.BOUND_MODELS) == set(rec.values())


def test_the_json_round_trip_keeps_every_field(solved):
    _, res = solved
    back = ao.Result.from_json(res.to_json())
    assert back.solver == res.solver        # dataclass equality, field by field
    assert isinstance(back.solver.gate, ao.GateRecord) and isinstance(back.solver.bounds, ao.BoundsRecord)


def test_the_former_keys_still_read_and_warn(solved):
    _, res = solved
    rec = res.solver
    with pytest.warns(DeprecationWarning, match="gate"):
        assert rec["gate"]["passed_by"] == rec.gate.passed_by
    with pytest.warns(DeprecationWarning):
        assert rec["bound_m"]["straight_line"] == rec.bounds.straight_line_m
    with pytest.warns(DeprecationWarning):
        assert rec.get("winner") == rec.winner and rec.get("no such key", 3) == 3
    assert "topology_search" in rec and "no such key" not in rec


def test_a_file_of_the_former_dict_loads_into_the_fields():
    former = {"nlp_solves": 3, "nlp_iterations": 40, "winner": "straight line", "topology_search": False,
              "bound_m": {"straight_line": 9.5, "detour": None, "region_graph": 9.7, "relaxation": None},
              "gap_to_straight_line_bound": 0.05, "gap_to_certified_bound": 0.03, "certified_capacity_share": 0.98,
              "region_graph_checks": [], "relaxation_checks": [],
              "gate": {"passed_by": "region-graph bound", "learned_estimate_m": None, "gap_to_learned_estimate": None},
              "planner": "rrt", "path_length_m": 120.5}
    rec = ao.SolveRecord.from_dict(json.loads(json.dumps(former)))
    assert (rec.nlp_solves, rec.winner, rec.topology_search) == (3, "straight line", False)
    assert rec.bounds.region_graph_m == 9.7 and rec.gate.passed_by == "region-graph bound"
    assert rec.method_stats == {"planner": "rrt", "path_length_m": 120.5}
    assert rec.to_dict() == former


def test_a_known_key_of_the_wrong_type_is_kept_as_it_came():
    rec = ao.SolveRecord.from_dict({"winner": 5, "gate": "yes", "nlp_solves": True})
    assert rec.winner is None and rec.gate is None and rec.nlp_solves is None
    assert rec.to_dict() == {"winner": 5, "gate": "yes", "nlp_solves": True}


_json = st.recursive(st.none() | st.booleans() | st.integers(-5, 5) | st.floats(allow_nan=False) | st.text(max_size=4),
                     lambda inner: st.lists(inner, max_size=3)
                     | st.dictionaries(st.text(max_size=4), inner, max_size=3),
                     max_leaves=8)
_keys = st.sampled_from(["winner", "gate", "bound_m", "nlp_solves", "mi", "certified", "regions", "prior",
                         "relaxation_checks", "certified_capacity_share", "x"])


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(_keys | st.text(max_size=6), _json, max_size=6))
def test_any_json_object_round_trips_unchanged(data):
    assert ao.SolveRecord.from_dict(data).to_dict() == data


def test_a_result_takes_the_former_dict_or_refuses_other_types():
    res = ao.Result("m", ao.Status.FAILED, None, None, solver={"winner": "a", "extra": 1})
    assert res.solver.winner == "a" and res.solver.method_stats == {"extra": 1}
    with pytest.raises(ao.InputError, match="solver"):
        ao.Result("m", ao.Status.FAILED, None, None, solver=[1, 2])


def test_writing_a_former_key_sets_its_field_or_the_method_stats():
    rec = ao.SolveRecord()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        rec["winner"] = "lateral"
        rec["planner"] = "astar"
        rec.update(regions=4, grid_shape=[3, 4])
    assert rec.winner == "lateral" and rec.regions == 4
    assert rec.method_stats == {"planner": "astar", "grid_shape": [3, 4]}
