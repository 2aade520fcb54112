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


@pytest.fixture(scope="module")
def certified_val_map():
    """Validation map 3: the pipeline's chain passes the gate by the relaxation alone."""
    scn = ao.split_scenarios("val")[3]
    return scn, ao.solve(scn, time_limit=60)


def test_the_pipeline_stops_at_a_relaxation_certificate_that_the_exact_model_confirms(certified_val_map):
    scn, res = certified_val_map
    assert res.feasible and res.solver["gate"]["passed_by"] == "relaxation bound (certified for the corridor model)"
    assert res.solver["topology_search"] is False
    threshold = res.solver["bound_m"]["relaxation"]
    d = res.metrics.d_max_m
    assert threshold < d
    # the bound it records is what the gate asks of it: the chain's capacity within the slack
    capacity = scn.channel.capacity_bps
    assert capacity(d) >= (1 - RefineOptions().quality_slack) * capacity(threshold) * (1 - 1e-9)
    assert res.solver["certified_capacity_share"] >= 1 - RefineOptions().quality_slack - 1e-9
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
    res = ao.solve(scn, time_limit=60, options=RefineOptions(relaxation_bound=False, topology_steps=()))
    assert res.solver["gate"]["passed_by"] != "relaxation bound (certified for the corridor model)"
    assert res.solver["bound_m"]["relaxation"] is None and res.solver["relaxation_checks"] == []


def test_the_option_is_checked():
    with pytest.raises(ao.InputError, match="relaxation_bound"):
        RefineOptions(relaxation_bound=1)
