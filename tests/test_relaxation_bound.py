"""The relaxation certificate: sound (never certified at or above a verified chain's longest
hop; where it certifies, the exact mixed-integer model agrees), and the quality gate's use of it."""

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt import (RefineOptions, build_corridor_problem, reach_pruned, relaxation_bound, solve_corridor_problem,
                         straight_line_bound)
from conftest import detour_chain, wall_scenario


def _longest_hop(chain) -> float:
    return float(np.linalg.norm(np.diff(chain, axis=0), axis=1).max())


def test_no_threshold_at_or_above_a_chain_is_certified_and_below_the_straight_line_all_are():
    scn = wall_scenario()
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    d = _longest_hop(detour_chain(scn))
    for factor in (1.0 + 1e-6, 1.05, 1.2):
        check = relaxation_bound(problem, factor * d)
        assert not check.certified and check.relaxed_m <= factor * d
    straight = straight_line_bound(scn)
    assert relaxation_bound(problem, 0.999 * straight).certified
    # reach alone: no region of hop 0 lies within a tenth of a hop of the gateway's far side
    far = relaxation_bound(problem, 0.1 * straight)
    assert far.certified and far.reason == "reach"


def test_a_stall_on_the_compact_form_is_settled_by_the_full_one(monkeypatch):
    from arm2air_opt.bounds import _relaxation as _relaxation_bound

    scn = wall_scenario()
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    threshold = 0.999 * straight_line_bound(scn)
    expected = relaxation_bound(problem, threshold)
    solve_it, solved = _relaxation_bound.solve_relaxation, []

    def stalls_on_the_compact_form(mip, deadline=None):
        solved.append(mip.copy_index.size > 0)
        return ("AlmostSolved", None) if not mip.copy_index.size else solve_it(mip, deadline)

    monkeypatch.setattr(_relaxation_bound, "solve_relaxation", stalls_on_the_compact_form)
    check = relaxation_bound(problem, threshold)
    assert solved == [False, True]                      # compact (box map: no copies), then full
    assert check.certified == expected.certified and check.reason == expected.reason


@pytest.fixture(scope="module")
def certified_val_map():
    """Validation map 3: without the region graph (which certifies it first, see
    test_region_graph_bound), the pipeline's chain passes the gate by the relaxation alone. The
    free-hop refinement is off: these tests are about the corridor model, whose chain this is."""
    scn = ao.split_scenarios("val")[3]
    return scn, ao.solve(scn, time_limit=60, options=RefineOptions(region_graph_bound=False, free_hop_rounds=0))


def test_the_pipeline_stops_at_a_relaxation_certificate_that_the_exact_model_confirms(certified_val_map):
    scn, res = certified_val_map
    assert res.feasible and res.solver.gate.passed_by == "relaxation bound (certified for the corridor model)"
    assert res.solver.topology_search is False
    threshold = res.solver.bounds.relaxation_m
    d = res.metrics.d_max_m
    assert threshold < d
    # the bound it records is what the gate asks of it: the chain's capacity within the slack
    capacity = scn.channel.capacity_bps
    assert capacity(d) >= (1 - RefineOptions().quality_slack) * capacity(threshold) * (1 - 1e-9)
    assert res.solver.bounds.certified_capacity_share >= 1 - RefineOptions().quality_slack - 1e-9
    # HiGHS, exact on the model: no chain with every hop at most the threshold
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    sol = solve_corridor_problem(reach_pruned(problem, threshold), "highs", time_limit=60,
                                 options={"cutoff": threshold})
    assert sol.status is ao.Status.INFEASIBLE
    # and the chain itself is a point below any threshold above it
    assert not relaxation_bound(problem, d * (1 + 1e-6)).certified


def test_reach_pruning_keeps_every_region_the_chain_uses(certified_val_map):
    scn, res = certified_val_map
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    assignment = ao.infer_assignment(problem, res.chain)
    assert assignment is not None
    pruned = reach_pruned(problem, res.metrics.d_max_m)
    assert pruned.allowed[np.arange(problem.n_hops), assignment].all()
    assert pruned.n_assignments < problem.n_assignments / 2


def test_without_the_relaxation_the_gate_does_not_pass_there(certified_val_map):
    scn, _ = certified_val_map
    res = ao.solve(scn, time_limit=60, options=RefineOptions(relaxation_bound=False, region_graph_bound=False,
                                                             topology_steps=()))
    assert res.solver.gate.passed_by != "relaxation bound (certified for the corridor model)"
    assert res.solver.bounds.relaxation_m is None and res.solver.bounds.relaxation_checks == []


def test_the_option_and_the_threshold_are_checked():
    with pytest.raises(ao.InputError, match="relaxation_bound"):
        RefineOptions(relaxation_bound=1)
    scn = wall_scenario()
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    for bad in (0.0, -1.0, float("nan"), True, "9"):
        with pytest.raises(ao.InputError, match="threshold_m"):
            relaxation_bound(problem, bad)
        with pytest.raises(ao.InputError, match="threshold_m"):
            reach_pruned(problem, bad)


def _gate_with(relaxation, detour=None):
    from arm2air_opt.refine._gate import QualityGate as _Gate
    scn = wall_scenario()
    return scn, _Gate(scn, None, RefineOptions().quality_slack, None, detour, relaxation)


def _cand(d):
    from types import SimpleNamespace
    return SimpleNamespace(feasible=True, metrics=SimpleNamespace(d_max_m=d))


def test_the_gate_solves_the_relaxation_only_when_allowed_once_per_chain_and_not_where_it_must_fail():
    calls = []
    optimum = 11.0

    def fake(threshold):
        calls.append(threshold)
        certified = threshold < optimum          # the corridor optimum is 11 m
        return ao.RelaxationBound(threshold, certified, "relaxation", None if certified else 0.9 * threshold)

    scn, gate = _gate_with(fake)
    assert gate.passed_by(_cand(12.0), costly=False) is None and calls == []
    assert gate.passed_by(_cand(12.0)) is None and len(calls) == 1        # T(12) is above 11: missed
    assert gate.passed_by(_cand(12.0)) is None and len(calls) == 1        # the same chain: not again
    assert gate.passed_by(_cand(12.5)) is None and len(calls) == 1        # a longer one must miss too
    passed = gate.passed_by(_cand(11.05))                                 # T(11.05) < 11: certified
    assert passed == "relaxation bound (certified for the corridor model)" and len(calls) == 2
    assert calls[-1] < 11.05 and gate.relaxation_m == calls[-1]
    capacity = scn.channel.capacity_bps
    assert capacity(11.05) >= (1 - gate.slack) * capacity(gate.relaxation_m)
    # a shorter chain passes on that bound without another solve
    assert gate.passed_by(_cand(11.0)) is not None and len(calls) == 2


def test_a_certificate_the_chain_does_not_meet_does_not_pass_it():
    # a relaxation that certifies only a threshold far below the one asked for
    scn, gate = _gate_with(lambda threshold: ao.RelaxationBound(0.5 * threshold, True, "relaxation"))
    assert gate.passed_by(_cand(12.0)) is None
    assert gate.relaxation_m is not None and gate.relaxation_m < 7.0


def test_the_record_keeps_the_pass_that_stopped_the_search():
    calls = []

    def fake(threshold):
        calls.append(threshold)
        return ao.RelaxationBound(threshold, True, "relaxation")

    scn, gate = _gate_with(fake)
    assert gate.passed_by(_cand(11.0)) == "relaxation bound (certified for the corridor model)"
    # the final adjustment's chain: a hair longer (a better objective), just short of the bound
    solver = ao.SolveRecord()
    longer = _cand(11.0 * (1 + 1e-6))
    assert gate.passed_by(longer, costly=False) is None
    gate.record(solver, longer)
    assert solver.gate.passed_by == "relaxation bound (certified for the corridor model)"
    assert solver.bounds.certified_capacity_share < 1 - gate.slack
    assert solver.bounds.relaxation_m == calls[0]


def test_under_a_passed_deadline_the_relaxation_certifies_nothing_and_big_models_are_skipped(monkeypatch):
    import time

    from arm2air_opt.bounds import _relaxation as _relaxation_bound

    scn = wall_scenario()
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    threshold = 0.999 * straight_line_bound(scn)
    assert relaxation_bound(problem, threshold).certified
    late = relaxation_bound(problem, threshold, time.perf_counter() - 1.0)
    assert not late.certified and late.reason == "solver: out of time"
    monkeypatch.setattr(_relaxation_bound, "_MAX_PAIRS", 1)
    skipped = relaxation_bound(problem, threshold, time.perf_counter() + 60.0)
    assert not skipped.certified and skipped.reason.startswith("skipped")
    assert relaxation_bound(problem, threshold).certified          # no deadline: no cap
