"""The region-graph certificate: sound (never certified at the exact optimum of the corridor
model, on hand-made and drawn cities, boxes and polytopes), tighter than the convex relaxation
where the relaxation blends regions, and the quality gate's use of it."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import arm2air_opt as ao
from arm2air_opt import (RefineOptions, RegionGraphChecks, build_corridor_problem, region_graph_bound, relaxation_bound,
                         solve_corridor_problem)
from conftest import corner_cut_corridors, detour_chain, wall_scenario


def _optimum(problem) -> float:
    sol = solve_corridor_problem(problem, "scip", time_limit=60)
    assert sol.status is ao.Status.OPTIMAL
    return float(sol.objective)


@pytest.fixture(scope="module")
def wall_problems():
    scn = wall_scenario()
    boxes = ao.free_space_corridors(scn)
    return {name: build_corridor_problem(scn, corridors)
            for name, corridors in (("boxes", boxes), ("polytopes", corner_cut_corridors(boxes)))}


@pytest.mark.parametrize("regions", ["boxes", "polytopes"])
def test_certified_just_below_the_exact_optimum_and_never_at_it(wall_problems, regions):
    problem = wall_problems[regions]
    optimum = _optimum(problem)
    for factor in (1.0, 1.0 + 1e-6, 1.1):
        check = region_graph_bound(problem, factor * optimum)
        assert not check.certified and check.emptied_hop is None
    # within 0.1 % of the optimum, where the convex relaxation cannot tell even 5 % below it
    check = region_graph_bound(problem, 0.999 * optimum)
    assert check.certified and 0 <= check.emptied_hop < problem.n_hops
    assert not relaxation_bound(problem, 0.95 * optimum).certified


def test_on_the_wall_scene_a_verified_chain_with_each_hop_in_one_region_is_not_certified_away():
    """The bound is sound for the corridor model's chains, not for every verified chain. The
    wall scene's hand-made detour is both: verified, and each of its hops in one free region.
    So the region graph must not certify that no chain of the model keeps every hop within
    the detour's longest."""
    scn = wall_scenario()
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    chain = detour_chain(scn)
    assert ao.evaluate(scn, chain).feasible and ao.infer_assignment(problem, chain) is not None
    d = float(np.linalg.norm(np.diff(chain, axis=0), axis=1).max())
    assert not region_graph_bound(problem, d).certified


def test_certified_thresholds_are_those_below_one_cut(wall_problems):
    problem = wall_problems["boxes"]
    optimum = _optimum(problem)
    factors = np.linspace(0.5, 1.2, 29)
    certified = [region_graph_bound(problem, f * optimum).certified for f in factors]
    # monotone: once a threshold is not certified, no larger one is
    assert certified == sorted(certified, reverse=True)
    assert certified[0] and not certified[-1]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(20.0, 60.0), st.floats(15.0, 65.0), st.floats(4.0, 16.0),
                          st.floats(4.0, 16.0), st.floats(6.0, 20.0)), min_size=1, max_size=3),
       st.integers(4, 8))
def test_never_above_the_exact_optimum_on_drawn_cities(blocks, relays):
    buildings = tuple(ao.Building.box([x, y, 0.0], [x + w, y + l, h], f"b{k}")
                      for k, (x, y, w, l, h) in enumerate(blocks))
    scn = wall_scenario(relays=relays, buildings=buildings)
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    if problem.empty_hops():
        return
    sol = solve_corridor_problem(problem, "scip", time_limit=60)
    if sol.status is ao.Status.INFEASIBLE:
        return          # no chain within r_max: no optimum to hold the bound to
    assert sol.status is ao.Status.OPTIMAL
    assert not region_graph_bound(problem, float(sol.objective) * (1 + 1e-6)).certified


def test_a_quick_check_deepened_is_the_deep_check(wall_problems):
    problem = wall_problems["boxes"]
    optimum = _optimum(problem)
    for factor in (0.9, 0.99, 0.999, 1.0):
        deep = region_graph_bound(problem, factor * optimum, sweeps=8)
        checks = RegionGraphChecks(problem)
        quick = checks.check(factor * optimum, sweeps=1)
        again = checks.check(factor * optimum, sweeps=8)
        assert (again.certified, again.emptied_hop, again.sweeps) == (deep.certified, deep.emptied_hop, deep.sweeps)
        assert quick.sweeps <= 1 and quick.certified <= again.certified
        # a propagation stops once its boxes settle: more sweeps change nothing
        assert again.settled or again.sweeps == 8
        if again.settled:
            assert checks.check(factor * optimum, sweeps=16) == again


@pytest.mark.parametrize("regions", ["boxes", "polytopes"])
def test_thresholds_asked_from_above_start_from_the_boxes_above_and_stay_sound(wall_problems, regions):
    problem = wall_problems[regions]
    optimum = _optimum(problem)
    factors = (1.2, 1.05, 1.0, 1.0 - 1e-6, 0.9995, 0.999, 0.99, 0.95)
    checks = RegionGraphChecks(problem)
    for factor in factors:                  # each new threshold starts from the one just above
        narrowed = checks.check(factor * optimum, sweeps=8)
        fresh = region_graph_bound(problem, factor * optimum, sweeps=8)
        assert fresh.certified <= narrowed.certified            # at least as tight
        assert not (narrowed.certified and factor >= 1.0)        # never past the exact optimum
    assert checks.check(0.999 * optimum).certified


def test_a_hop_without_regions_is_certified_at_once(wall_problems):
    problem = wall_problems["boxes"]
    allowed = problem.allowed.copy()
    allowed[3] = False
    check = region_graph_bound(problem.with_allowed(allowed, "hop 3 emptied"), 1e3)
    assert check.certified and check.emptied_hop == 3


def test_the_threshold_the_sweeps_and_the_option_are_checked(wall_problems):
    problem = wall_problems["boxes"]
    for bad in (0.0, -1.0, float("nan"), True, "9"):
        with pytest.raises(ao.InputError, match="threshold_m"):
            region_graph_bound(problem, bad)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ao.InputError, match="sweeps"):
            region_graph_bound(problem, 10.0, sweeps=bad)
    with pytest.raises(ao.InputError, match="region_graph_bound"):
        RefineOptions(region_graph_bound=1)


def test_the_pipeline_stops_at_a_region_graph_certificate_that_the_exact_model_confirms():
    """Validation map 3: the pipeline's chain passes the gate by the region graph, which the
    relaxation could only do at the gate's looser threshold. (The free-hop refinement is off: a
    corridor bound is about the corridor model's chains.)"""
    scn = ao.split_scenarios("val")[3]
    res = ao.solve(scn, time_limit=60, options=RefineOptions(free_hop_rounds=0))
    assert res.feasible and res.solver.gate.passed_by == "region-graph bound (certified for the corridor model)"
    assert res.solver.topology_search is False and res.solver.bounds.relaxation_checks == []
    threshold = res.solver.bounds.region_graph_m
    d = res.metrics.d_max_m
    capacity = scn.channel.capacity_bps
    assert threshold < d and capacity(d) >= (1 - RefineOptions().quality_slack) * capacity(threshold) * (1 - 1e-9)
    assert res.solver.bounds.certified_capacity_share >= 1 - RefineOptions().quality_slack - 1e-9
    assert any(c["certified"] and c["threshold_m"] == threshold for c in res.solver.bounds.region_graph_checks)
    # exact on the model: no chain with every hop at most the threshold
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    sol = solve_corridor_problem(ao.reach_pruned(problem, threshold), "highs", time_limit=60,
                                 options={"cutoff": threshold})
    assert sol.status is ao.Status.INFEASIBLE


def _cand(d):
    from types import SimpleNamespace
    return SimpleNamespace(feasible=True, metrics=SimpleNamespace(d_max_m=d))


def test_the_gate_checks_quickly_then_deeply_and_never_again_what_it_knows():
    from arm2air_opt.refine._gate import QualityGate as _Gate

    calls = []

    def fake(threshold, sweeps):         # the corridor optimum is 11 m; only 8 sweeps show it
        calls.append((threshold, sweeps))
        certified = threshold < 11.0 and sweeps >= 8
        return ao.RegionGraphBound(threshold, certified, 0 if certified else None, sweeps, certified)

    scn = wall_scenario()
    gate = _Gate(scn, None, 0.015, None, None, None, fake, (2, 8))
    label = "region-graph bound (certified for the corridor model)"
    assert gate.passed_by(_cand(11.05), costly=False) is None and [s for _, s in calls] == [2]
    assert gate.passed_by(_cand(11.05), costly=False) is None and len(calls) == 1     # known
    assert gate.passed_by(_cand(11.05)) == label and [s for _, s in calls] == [2, 8]   # deepened
    threshold = calls[-1][0]
    assert threshold < 11.05 and gate.region_graph_m == threshold
    assert gate.passed_by(_cand(11.0)) == label and len(calls) == 2       # shorter: on that bound
    # a longer chain needs a threshold above the optimum: a deep check misses, and then neither a
    # quick nor a deep one is asked for it or any longer chain
    assert gate.passed_by(_cand(11.5)) is None and calls[-1][1] == 8 and len(calls) == 3
    assert gate.passed_by(_cand(11.5), costly=False) is None and gate.passed_by(_cand(11.6)) is None
    assert len(calls) == 3
    # firm_up asks, quickly, whether a chain that passed is within the aimed share: not for one
    # the bound already holds that close
    gate.firm_up(_cand(11.0), 0.99)
    assert len(calls) == 3 and gate.certified_share(_cand(11.0)) >= 0.99
    assert gate.certified_share(_cand(11.05)) < 0.99
    gate.firm_up(_cand(11.05), 0.99)
    assert len(calls) == 4 and calls[-1][1] == 2 and 11.05 > calls[-1][0] > threshold


def test_a_passed_deadline_stops_the_propagation_and_a_later_check_goes_on(wall_problems):
    import time

    problem = wall_problems["boxes"]
    fresh = region_graph_bound(problem, 0.5 * problem.region_hi.max())
    checks = RegionGraphChecks(problem)
    late = checks.check(fresh.threshold_m, deadline=time.perf_counter() - 1.0)
    assert late.sweeps == 0 and not late.settled and (not late.certified or late.emptied_hop is not None)
    again = checks.check(fresh.threshold_m)
    assert (again.certified, again.emptied_hop, again.sweeps) == (fresh.certified, fresh.emptied_hop, fresh.sweeps)
