"""Time limits: every backend's own time-out path, and the deadline branch of ``solve`` in a
fresh process. Statuses and messages are asserted, never times."""

from __future__ import annotations

import json
import logging
import re
import subprocess
import sys

import pytest

import arm2air_opt as ao


@pytest.fixture(scope="module")
def downtown_problem():
    """A 121-region corridor model that no backend finishes in a fraction of a second."""
    scn = ao.generate_city("downtown", 7)
    return ao.build_corridor_problem(scn, ao.free_space_corridors(scn))


@pytest.mark.parametrize("backend,limit,message", [
    ("scip", 0.05, r"SCIP status 'timelimit'"),
    ("highs", 0.05, r"HiGHS status kTimeLimit"),
    ("drake-bnb", 0.05, r"did not finish within its 0.05 s limit"),
    # Clarabel stops at its own limit (Drake: kSolverSpecificError), or building the graph
    # already took the limit: both are time-outs, not failures
    ("gcs", 0.5, r"Clarabel stopped at its limit \(MaxTime|building the graph .* took the whole 0.5 s limit"),
])
def test_each_backend_times_out_at_a_tiny_limit(downtown_problem, backend, limit, message):
    sol = ao.solve_corridor_problem(downtown_problem, backend, time_limit=limit)
    assert sol.status is ao.Status.TIMEOUT, (sol.status, sol.message)
    assert sol.relays is None and sol.objective is None
    assert sol.to_dict()["status"] == "timeout"
    assert re.search(message, sol.message), sol.message


def test_gcs_keeps_drake_quiet_unless_verbose(capfd, downtown_problem):
    pytest.importorskip("pydrake.geometry.optimization")   # pydrake sets its logger's level on import
    before = logging.getLogger("drake").level
    # Drake logs INFO lines at every GCS solve; a handler on the root logger would print them
    root = logging.getLogger()
    handler = logging.StreamHandler(sys.stderr)
    root.addHandler(handler)
    try:
        ao.solve_corridor_problem(downtown_problem, "gcs", time_limit=0.5)
        quiet = capfd.readouterr().err
        verbose = ao.solve_corridor_problem(downtown_problem, "gcs", time_limit=0.5, options={"verbose": True})
        loud = capfd.readouterr().err
    finally:
        root.removeHandler(handler)
    assert "Clarabel" not in quiet and "GCS" not in quiet, quiet
    assert logging.getLogger("drake").level == before                 # restored after each call
    # The relaxation ran (Drake spoke) unless building the graph took the whole limit, which
    # the solution's message says (on a loaded machine it does; stderr is then empty).
    if "took the whole" not in verbose.message:
        assert "Clarabel" in loud or "GCS" in loud, (verbose.message, loud)


_CHILD = """
import json, sys
import arm2air_opt as ao
scn = ao.import_cityjson(ao.shipped_city("delft"))
for method in ("arm2air", "micp", "nlp"):
    res = ao.solve(scn, method=method, time_limit=0.05)
    print(json.dumps({"method": method, "status": res.status.value, "message": res.message,
                      "ran_out_in": res.solver.ran_out_in, "chain": res.chain is not None,
                      "stages": sorted(res.timings_s)}))
"""


def test_a_fresh_process_solve_past_its_deadline_says_which_stage_ran_out():
    # Delft's Iris corridors take seconds cold: every method runs out inside them.
    done = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = [json.loads(line) for line in done.stdout.splitlines()]
    assert [r["method"] for r in rows] == ["arm2air", "micp", "nlp"]
    for r in rows:
        assert r["status"] == "timeout", r
        assert r["ran_out_in"], r
        assert r["message"].startswith(f"the time limit of 0.05 s ran out during {r['ran_out_in']}"), r
        assert "Iris" in r["ran_out_in"] and not r["chain"], r
        assert "corridors" in r["stages"] and "total" in r["stages"], r


def test_no_nlp_of_a_new_size_is_built_with_less_time_left_than_a_build_took(monkeypatch):
    """A build cannot stop part-way (seconds at 50 relays): with less time left than the last
    build for the relay count took, a polish that needs a new build is not begun, and the
    Result says which stage the time ran out in."""
    from arm2air_opt.refine import _context
    scn = ao.generate_city("downtown", 7)
    monkeypatch.setattr(_context, "_BUILT", set())                  # as if no build were made yet
    monkeypatch.setattr(_context, "_BUILD_S", {scn.relays: 1e6})    # and one took longer than any limit
    res = ao.solve(scn, time_limit=30)
    assert res.status is ao.Status.TIMEOUT, (res.status, res.message)
    assert "too little time left to build" in res.solver.ran_out_in
    assert res.solver.nlp_status and all("less than a build" in s for s in res.solver.nlp_status)
    assert not _context._BUILT                                      # and no build was begun
