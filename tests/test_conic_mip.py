"""The corridor model's conic MIP, as written for the backends: a chain with its assignment is
a point of it in both forms, a relay outside its region is not, and with one region per hop
its relaxation is the assignment's cone program."""

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt import assignment_bound, build_corridor_problem, infer_assignment, to_conic_mip
from arm2air_opt._relaxation_bound import solve_relaxation
from conftest import detour_chain, wall_scenario

_TOL = 1e-9


@pytest.fixture(scope="module")
def wall():
    scn = wall_scenario()
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    chain = detour_chain(scn)
    assignment = infer_assignment(problem, chain)
    assert assignment is not None
    return scn, problem, chain, assignment


def _point(mip, problem, chain, assignment) -> np.ndarray:
    """z of the chain: relays, longest hop, the assignment's binaries and (hull form) the
    copy of each relay end in its hop's region, zero in the others."""
    z = np.zeros(mip.n_vars)
    relays = chain[1:-1]
    z[mip.x_index] = relays
    z[mip.d_index] = np.linalg.norm(np.diff(chain, axis=0), axis=1).max()
    for k, (h, r) in zip(mip.y_index, mip.y_pairs):
        z[k] = float(assignment[h] == r)
    if mip.form == "hull":
        copy = mip.y_index[-1] + 1                                    # the first copy variable
        for h in range(problem.n_hops):
            for i in (h, h + 1):
                if 1 <= i <= problem.n_relays:
                    for r in np.flatnonzero(problem.allowed[h]):
                        if r == assignment[h]:
                            z[copy:copy + 3] = relays[i - 1]
                        copy += 3
        assert copy == mip.n_vars
    return z


def _violation(mip, z) -> float:
    rows = mip.M @ z
    worst = max(np.max(mip.row_lo - rows, initial=0.0), np.max(rows - mip.row_hi, initial=0.0),
                np.max(mip.lb - z, initial=0.0), np.max(z - mip.ub, initial=0.0))
    for G, h, t in mip.cones:
        worst = max(worst, np.linalg.norm(G @ z + h) - z[t])
    return float(worst)


@pytest.mark.parametrize("form", ["bigm", "hull"])
def test_a_chain_with_its_assignment_is_a_point_of_the_model(wall, form):
    scn, problem, chain, assignment = wall
    mip = to_conic_mip(problem, form)
    assert _violation(mip, _point(mip, problem, chain, assignment)) <= _TOL
    # the same binaries with a relay moved into the wall break some row
    moved = chain.copy()
    moved[4] = [45.0, 45.0, 5.0]
    assert _violation(mip, _point(mip, problem, moved, assignment)) > 0.1


@pytest.mark.parametrize("form", ["bigm", "hull"])
def test_with_one_region_per_hop_the_relaxation_is_the_cone_program(wall, form):
    scn, problem, chain, assignment = wall
    mip = to_conic_mip(problem.fix_assignment(assignment), form)
    status, z = solve_relaxation(mip)
    assert status == "solved"
    assert z[mip.d_index] == pytest.approx(assignment_bound(problem, assignment).longest_hop_m, rel=1e-6)


@pytest.mark.parametrize("form", ["bigm", "hull"])
def test_the_relaxation_leaves_out_only_bounds_that_the_rows_imply(wall, form):
    from dataclasses import replace

    scn, problem, chain, assignment = wall
    mip = to_conic_mip(problem, form)
    assert mip.ub_implied[mip.y_index].all() and not mip.lb_implied[mip.y_index].any()
    assert not (mip.lb_implied[mip.x_index].any() or mip.ub_implied[mip.x_index].any())
    lean, z = solve_relaxation(mip)
    full, z_full = solve_relaxation(replace(mip, lb_implied=None, ub_implied=None))
    assert lean == full == "solved"
    assert z[mip.d_index] == pytest.approx(z_full[mip.d_index], rel=1e-7)
    # the bounds left out hold at the relaxed solution all the same
    assert np.all(z <= mip.ub + 1e-7) and np.all(z >= mip.lb - 1e-7)
