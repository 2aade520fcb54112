"""The cone bound of an assignment: the shortest longest hop with each hop in its regions,
checked against an independent conic formulation (cvxpy with SCS), against chains that have
the assignment, and as the screen of the refinement's candidates."""

import cvxpy as cp
import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt import (RefineOptions, SolveContext, assignment_bound, build_corridor_problem,
                         infer_assignment)
from conftest import detour_chain, wall_scenario


@pytest.fixture(scope="module")
def wall_problem():
    scn = wall_scenario()
    return scn, build_corridor_problem(scn, ao.free_space_corridors(scn))


def _cvxpy_bound(problem, assignment) -> float:
    """The same program written independently, solved by SCS."""
    n = problem.n_relays
    x = cp.Variable((n, 3))
    t = cp.Variable()
    nodes = [problem.gateway] + [x[i] for i in range(n)] + [problem.target]
    cons = [x >= np.tile(problem.lo, (n, 1)), x <= np.tile(problem.hi, (n, 1))]
    for h, r in enumerate(assignment):
        cons.append(cp.norm(nodes[h + 1] - nodes[h]) <= t)
        for node in (h, h + 1):
            if 1 <= node <= n:
                cons.append(problem.A[r] @ x[node - 1] <= problem.b[r])
    prob = cp.Problem(cp.Minimize(t), cons)
    prob.solve(solver=cp.SCS, eps=1e-7, max_iters=200_000)
    return float(t.value)


def test_the_bound_equals_an_independent_formulation_and_is_attained(wall_problem):
    scn, problem = wall_problem
    assignment = infer_assignment(problem, detour_chain(scn))
    assert assignment is not None
    bound = assignment_bound(problem, assignment)
    assert bound.longest_hop_m == pytest.approx(_cvxpy_bound(problem, assignment), rel=1e-4)
    # its chain has that assignment and that longest hop
    chain = np.vstack([scn.gateway, bound.relays, scn.target])
    for h, r in enumerate(assignment):
        for node in chain[h:h + 2]:
            if not (np.allclose(node, scn.gateway) or np.allclose(node, scn.target)):
                assert np.all(problem.A[r] @ node <= problem.b[r] + 1e-6)
    assert np.linalg.norm(np.diff(chain, axis=0), axis=1).max() == pytest.approx(bound.longest_hop_m, rel=1e-6)


def test_a_chain_with_the_assignment_is_never_shorter_than_the_bound(wall_problem):
    scn, problem = wall_problem
    chain = detour_chain(scn)
    bound = assignment_bound(problem, infer_assignment(problem, chain))
    assert bound.longest_hop_m <= np.linalg.norm(np.diff(chain, axis=0), axis=1).max() + 1e-9
    # and the NLP polish with that assignment reaches it (no separation binds here)
    ctx = SolveContext(scn, method="arm2air", time_limit=60, options=RefineOptions(), backend=None,
                       warm_start=None, prior=None, rng=np.random.default_rng(0), method_options=None,
                       corridors=None)
    cand = ctx.polish("detour", chain[1:-1], assignment=infer_assignment(problem, chain))
    assert cand.feasible
    assert bound.longest_hop_m <= cand.metrics.d_max_m * (1 + 1e-6)
    assert cand.metrics.d_max_m == pytest.approx(bound.longest_hop_m, rel=5e-3)
    assert bound.cannot_beat(bound.longest_hop_m) and not bound.cannot_beat(1.01 * bound.longest_hop_m)


def test_regions_that_do_not_meet_have_no_chain(wall_problem):
    scn, problem = wall_problem
    r_far = [r for r in range(problem.n_regions) if not problem.adjacent[0, r]]
    assert r_far, "the wall map has regions that do not meet region 0"
    assignment = np.zeros(problem.n_hops, dtype=int)
    assignment[len(assignment) // 2:] = r_far[0]
    bound = assignment_bound(problem, assignment)
    assert bound.longest_hop_m == np.inf and bound.relays is None
    assert bound.cannot_beat(1e9)


def test_the_pipeline_does_not_polish_what_cannot_beat_its_best(wall_problem):
    """Two proposals with one assignment (and the coarse grid route): the second is not
    polished again."""
    scn, _ = wall_problem
    relays = detour_chain(scn)[1:-1]
    start = ao.Proposals(np.stack([relays, relays + 0.01]), ("a", "b"), None)

    class _Twice:
        name = "twice"

        def propose(self, scenario):
            return relays

        def proposals(self, scenario):
            return start

    res = ao.solve(scn, warm_start=_Twice(), time_limit=60,
                   options=ao.RefineOptions(lateral_samples=0, overfly_samples=0, learned_slack=None,
                                            detour_bound=False, region_graph_bound=False))
    assert res.feasible
    assert res.solver.candidates_screened_out >= 1
    assert res.solver.candidates_polished <= 2


def test_a_malformed_assignment_is_refused_with_its_field(wall_problem):
    _, problem = wall_problem
    for bad in ([0, 1], np.full(problem.n_hops, problem.n_regions), np.full(problem.n_hops, 0.5), "0"):
        with pytest.raises(ao.InputError) as err:
            assignment_bound(problem, bad)
        assert err.value.field == "assignment"
