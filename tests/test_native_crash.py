"""Native solver crashes end a child process, never the caller: the maps whose SCIP solve
aborted the process, a real crash of SCIP's bundled METIS, and injected signals, hangs and
exceptions in the child of every exact backend."""

from __future__ import annotations

import numpy as np
import pytest

import arm2air_opt as ao

from conftest import wall_scenario

FAULT = "arm2air_opt.model._isolate._fault_for_tests"        # the runner's test seam


def _wall_problem(relays: int = 7):
    scn = wall_scenario(relays=relays)
    return scn, ao.build_corridor_problem(scn, ao.free_space_corridors(scn, margin_m=0.25))


def _check_result(scn: ao.Scenario, res: ao.Result) -> None:
    """SCIP ends the solve by itself (its optimum or its time limit), never by a crash or a kill,
    and the Result says what that end allows: no failed or infeasible status (the city
    generator proved that a chain exists), a reported chain that verifies, no chain without
    the backend's solution."""
    mi = res.solver.mi[0]
    assert mi["backend"] == "scip" and "signal" not in mi, mi
    # a crash reads "scip crashed: ..." and a kill "did not finish within ...": SCIP itself no longer dies
    assert mi["message"].startswith("SCIP status "), mi["message"]
    assert mi["status"] in ("optimal", "timeout"), mi
    assert f"scip: {mi['message']}" in res.message, res.message
    assert res.status in (ao.Status.OPTIMAL, ao.Status.FEASIBLE, ao.Status.TIMEOUT), res.message
    assert res.solver.certified is (mi["status"] == "optimal")
    if res.status is ao.Status.OPTIMAL:
        assert res.solver.certified
    assert res.feasible or res.status is ao.Status.TIMEOUT
    if res.feasible:                                # whatever the status, the chain verifies
        m = ao.evaluate(scn, res.chain)
        assert m.feasible
        # the straight-line bound holds for every verified chain
        assert m.d_max_m >= ao.straight_line_bound(scn) * (1 - 1e-9)
    elif "ran_out_in" not in res.solver:            # a time-out of SCIP's own, not of the polish
        assert mi["status"] == "timeout"
    if mi["objective_m"] is None:                   # nothing to polish: no chain at all
        assert res.status is ao.Status.TIMEOUT and res.chain is None and res.metrics is None


def test_the_reproducer_map_gives_a_result():
    # Aborted the process with "free(): invalid pointer" inside SCIP's METIS before.
    scn = ao.generate_city("downtown", 21428515, relays=10, scale_v=1)
    _check_result(scn, ao.solve(scn, method="micp", time_limit=8))


def test_a_15_relay_map_gives_a_result():
    scn = ao.generate_city("downtown", 21428515, relays=15, scale_v=1)
    _check_result(scn, ao.solve(scn, method="micp", time_limit=8))


@pytest.mark.slow
@pytest.mark.parametrize("relays", [10, 15])
def test_the_crash_maps_run_to_a_long_limit_without_a_crash(relays):
    # Long enough for SCIP's NLP heuristics to reach the METIS ordering that aborted it.
    scn = ao.generate_city("downtown", 21428515, relays=relays, scale_v=1)
    _check_result(scn, ao.solve(scn, method="micp", time_limit=60))


def test_a_real_metis_crash_of_scip_ends_only_its_child(tmp_path):
    # Forcing MUMPS to order with METIS (what it picks by itself on larger NLP systems)
    # runs the heap overflow of SCIP's bundled METIS on a small model. Whether glibc then
    # aborts depends on the sizes METIS allocates on the solve's path (most runs here abort),
    # so each run must either solve or fail naming the signal, and the caller lives on.
    _, prob = _wall_problem()
    metis = tmp_path / "ipopt.opt"
    metis.write_text("mumps_pivot_order 5\n")
    for _ in range(3):
        sol = ao.solve_corridor_problem(prob, "scip", time_limit=20,
                                        options={"params": {"nlpi/ipopt/optfile": str(metis)}})
        assert sol.status in (ao.Status.OPTIMAL, ao.Status.FAILED), sol.message
        if sol.status is ao.Status.FAILED:
            assert "crashed" in sol.message and sol.stats["signal"] in ("SIGABRT", "SIGSEGV"), sol.message
            assert sol.relays is None
    again = ao.solve_corridor_problem(prob, "scip", time_limit=20)  # the default orders with AMD
    assert again.status is ao.Status.OPTIMAL, again.message


@pytest.mark.parametrize("backend", ["scip", "highs", "drake-bnb"])
@pytest.mark.parametrize("fault", ["SIGSEGV", "SIGABRT"])
def test_a_child_killed_by_a_signal_becomes_failed(monkeypatch, backend, fault):
    _, prob = _wall_problem()
    monkeypatch.setattr(FAULT, fault)
    sol = ao.solve_corridor_problem(prob, backend, time_limit=20)
    assert sol.status is ao.Status.FAILED
    assert fault in sol.message and sol.stats["signal"] == fault
    assert sol.relays is None and sol.objective is None
    monkeypatch.setattr(FAULT, None)
    assert ao.solve_corridor_problem(prob, backend, time_limit=20).status is ao.Status.OPTIMAL


def test_solve_reports_a_crashed_backend(monkeypatch):
    scn, _ = _wall_problem()
    monkeypatch.setattr(FAULT, "SIGSEGV")
    res = ao.solve(scn, method="micp", time_limit=20)
    mi = res.solver.mi[0]
    assert mi["status"] == "failed" and mi["signal"] == "SIGSEGV" and mi["objective_m"] is None
    # micp verifies nothing before its backend: no chain met along the way to fall back on
    assert res.status is ao.Status.FAILED and res.chain is None and res.metrics is None
    assert res.message == f"scip: {mi['message']}" and "crashed" in res.message and "SIGSEGV" in res.message
    assert res.solver.certified is False and "mi_longest_hop_m" not in res.solver


@pytest.mark.parametrize("backend", ["scip", "drake-bnb"])
def test_a_hang_past_the_limit_becomes_a_timeout(monkeypatch, backend):
    _, prob = _wall_problem()
    monkeypatch.setattr(FAULT, "hang")
    sol = ao.solve_corridor_problem(prob, backend, time_limit=0.3)
    assert sol.status is ao.Status.TIMEOUT
    assert "killed" in sol.message and sol.relays is None


def test_an_exception_in_the_child_becomes_failed(monkeypatch):
    _, prob = _wall_problem()
    monkeypatch.setattr(FAULT, "raise")
    sol = ao.solve_corridor_problem(prob, "highs", time_limit=20)
    assert sol.status is ao.Status.FAILED
    assert sol.message == "RuntimeError: fault injected for a test"


def test_a_child_solution_equals_the_models_optimum_and_records_its_overhead():
    # The model crosses to the child as arrays: the optimum found there must be the one the
    # model has here (the longest hop recomputed from the returned points).
    scn, prob = _wall_problem()
    sol = ao.solve_corridor_problem(prob, "scip", time_limit=30)
    assert sol.status is ao.Status.OPTIMAL
    chain = np.vstack([scn.gateway, sol.relays, scn.target])
    assert sol.objective == pytest.approx(np.max(np.linalg.norm(np.diff(chain, axis=0), axis=1)))
    assert sol.bound <= sol.objective * (1 + 1e-6)
    assert 0.0 <= sol.stats["isolation_overhead_s"] < sol.time_s


def test_payloads_round_trip_arrays_and_json_and_refuse_objects(tmp_path):
    from arm2air_opt.model._isolate import read_payload, write_payload

    rng = np.random.default_rng(3)
    payload = {"f": rng.normal(size=(4, 3)), "i": np.arange(7, dtype=np.int32), "b": rng.random(5) > 0.5,
               "empty": np.zeros((0, 2)), "scalar": np.float64(2.5), "n": 3, "inf": float("inf"),
               "nested": {"params": {"limits/gap": 1e-4, "name": "x"}, "list": [1, 2]}}
    write_payload(tmp_path / "p", payload)
    back = read_payload(tmp_path / "p")
    assert set(back) == set(payload)
    for key in ("f", "i", "b", "empty"):
        assert back[key].dtype == payload[key].dtype and np.array_equal(back[key], payload[key])
    assert back["scalar"] == 2.5 and back["n"] == 3 and back["inf"] == float("inf")
    assert back["nested"] == payload["nested"]
    with pytest.raises(TypeError, match="dtype object"):
        write_payload(tmp_path / "q", {"o": np.array([object()])})
    with pytest.raises(TypeError, match="cannot travel"):
        write_payload(tmp_path / "q", {"o": object()})


def test_the_solver_helper_starts_in_the_folder_that_holds_this_copy_of_the_package():
    """Where the helper starts decides which copy of the package it imports (its ``-c`` path
    comes first): the folder must hold ``arm2air_opt`` itself, this very copy."""
    from pathlib import Path

    from arm2air_opt.model import _isolate

    root = _isolate.package_root()
    assert (root / "arm2air_opt" / "model" / "_isolate.py").samefile(Path(_isolate.__file__))
