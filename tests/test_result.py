import json

import numpy as np
import pytest

import arm2air_opt as ao
from conftest import detour_chain


def test_result_json_round_trip(wall, tmp_path):
    m = ao.evaluate(wall, detour_chain(wall), prior=ao.straight_chain(wall))
    res = ao.Result("hand", ao.Status.FEASIBLE, m.chain, m, {"total": 0.5}, {"iterations": 3}, "ok")
    path = tmp_path / "r.json"
    res.to_json(path)
    again = ao.Result.load(path)
    assert again.method == "hand" and again.status is ao.Status.FEASIBLE
    assert np.array_equal(again.chain, res.chain) and again.metrics == m
    assert again.timings_s == {"total": 0.5} and again.solver.to_dict() == {"iterations": 3}
    data = json.loads(path.read_text())
    assert data["status"] == "feasible" and data["metrics"]["constraints"]["los"] is True
    assert ao.Result.from_json(res.to_json()).metrics == m


def test_a_chain_that_fails_the_verifier_cannot_be_reported_feasible(wall):
    m = ao.evaluate(wall, ao.straight_chain(wall))
    for status in (ao.Status.FEASIBLE, ao.Status.OPTIMAL):
        with pytest.raises(ao.InputError, match="cannot be reported feasible"):
            ao.Result("liar", status, m.chain, m)
    assert not ao.Result("honest", ao.Status.INFEASIBLE, m.chain, m).feasible


def test_status_parsing():
    assert ao.Status.parse("TIMEOUT") is ao.Status.TIMEOUT
    with pytest.raises(ao.InputError, match="status"):
        ao.Status.parse("done")


def test_a_result_file_with_incomplete_metrics_is_an_input_error(wall):
    m = ao.evaluate(wall, ao.straight_chain(wall))
    data = ao.Result("x", ao.Status.INFEASIBLE, m.chain, m).to_dict()
    del data["metrics"]["c_bot_bps"]
    with pytest.raises(ao.InputError, match="metrics.c_bot_bps"):
        ao.Result.from_dict(data)
