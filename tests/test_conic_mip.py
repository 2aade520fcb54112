"""The corridor model's conic MIP, as written for the backends: a chain with its assignment is
a point of it in every form, on box and polytope regions, a relay outside its region is not;
box regions need no face rows; the forms relax as tightly as they should, and with one region
per hop the relaxation is the assignment's cone program."""

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt import assignment_bound, build_corridor_problem, infer_assignment, to_conic_mip
from arm2air_opt.bounds._relaxation import solve_relaxation
from conftest import corner_cut_corridors, detour_chain, wall_scenario

_TOL = 1e-9


@pytest.fixture(scope="module")
def wall():
    scn = wall_scenario()
    problem = build_corridor_problem(scn, ao.free_space_corridors(scn))
    chain = detour_chain(scn)
    assignment = infer_assignment(problem, chain)
    assert assignment is not None
    return scn, problem, chain, assignment


@pytest.fixture(scope="module")
def cut_wall(wall):
    """The wall map's boxes with a corner cut off each: the same regions for the chain, as
    polytopes."""
    scn, _, chain, _ = wall
    problem = build_corridor_problem(scn, corner_cut_corridors(ao.free_space_corridors(scn)))
    assignment = infer_assignment(problem, chain)
    assert assignment is not None
    return scn, problem, chain, assignment


FORMS = [("bigm", False), ("bigm", True), ("hull", False), ("hull", True)]


def _violation(mip, z) -> float:
    rows = mip.M @ z
    worst = max(np.max(mip.row_lo - rows, initial=0.0), np.max(rows - mip.row_hi, initial=0.0),
                np.max(mip.lb - z, initial=0.0), np.max(z - mip.ub, initial=0.0))
    for G, h, t in mip.cones:
        worst = max(worst, np.linalg.norm(G @ z + h) - z[t])
    return float(worst)


@pytest.mark.parametrize("regions", ["wall", "cut_wall"])
@pytest.mark.parametrize("form, compact", FORMS)
def test_a_chain_with_its_assignment_is_a_point_of_the_model(regions, form, compact, request):
    scn, problem, chain, assignment = request.getfixturevalue(regions)
    mip = to_conic_mip(problem, form, compact=compact)
    assert _violation(mip, mip.point(chain, assignment)) <= _TOL
    # the same binaries with a relay moved into the wall break some row
    moved = chain.copy()
    moved[4] = [45.0, 45.0, 5.0]
    assert _violation(mip, mip.point(moved, assignment)) > 0.1


def test_compact_box_regions_need_no_face_rows_and_polytopes_keep_theirs(wall, cut_wall):
    """Compact, on a box map both forms are one model: each relay end in its region's box by
    six rows, the regions' faces all implied. A cut corner keeps one face row (big-M) or copy
    (hull) per pair. The full forms keep every face, or copy every pair."""
    _, boxes, _, _ = wall
    bigm, hull = to_conic_mip(boxes, "bigm", compact=True), to_conic_mip(boxes, "hull", compact=True)
    assert (bigm.M != hull.M).nnz == 0 and bigm.n_vars == hull.n_vars and hull.copy_index.size == 0
    ends = 2 * boxes.n_relays
    overlap = int(boxes.allowed[:-1].sum() + boxes.allowed[1:].sum())     # a row per region, both ways
    assert bigm.n_rows == boxes.n_hops + overlap + 6 * ends
    _, cut, _, _ = cut_wall
    n_end_pairs = sum(int(cut.allowed[h].sum()) * ((h >= 1) + (h < cut.n_relays)) for h in range(cut.n_hops))
    assert to_conic_mip(cut, "bigm", compact=True).n_rows == bigm.n_rows + n_end_pairs   # one face per pair
    assert len(to_conic_mip(cut, "hull", compact=True).copy_index) == ends + n_end_pairs  # + a box copy per end
    assert len(to_conic_mip(boxes, "hull").copy_index) == n_end_pairs
    faces = to_conic_mip(boxes, "bigm").n_rows - boxes.n_hops - overlap      # no box rows: faces only
    assert faces >= n_end_pairs


@pytest.mark.parametrize("regions", ["wall", "cut_wall"])
def test_the_hull_relaxes_to_one_bound_in_both_writings_and_big_m_no_higher(regions, request):
    scn, problem, chain, assignment = request.getfixturevalue(regions)
    relaxed = {}
    for form, compact in FORMS:
        mip = to_conic_mip(problem, form, compact=compact)
        status, z = solve_relaxation(mip)
        assert status == "solved"
        relaxed[form, compact] = z[mip.d_index]
    assert relaxed["hull", True] == pytest.approx(relaxed["hull", False], rel=1e-6)
    # big-M relaxes no higher than the hull; compact, on boxes, just as high
    assert relaxed["bigm", False] <= relaxed["bigm", True] * (1 + 1e-6)
    assert relaxed["bigm", True] <= relaxed["hull", True] * (1 + 1e-6)
    if regions == "wall":
        assert relaxed["bigm", True] == pytest.approx(relaxed["hull", True], rel=1e-6)


@pytest.mark.parametrize("form, compact", FORMS)
def test_with_one_region_per_hop_the_relaxation_is_the_cone_program(wall, form, compact):
    scn, problem, chain, assignment = wall
    mip = to_conic_mip(problem.fix_assignment(assignment), form, compact=compact)
    status, z = solve_relaxation(mip)
    assert status == "solved"
    assert z[mip.d_index] == pytest.approx(assignment_bound(problem, assignment).longest_hop_m, rel=1e-6)


@pytest.mark.parametrize("form, compact", FORMS)
def test_the_relaxation_leaves_out_only_bounds_that_the_rows_imply(wall, form, compact):
    from dataclasses import replace

    scn, problem, chain, assignment = wall
    mip = to_conic_mip(problem, form, compact=compact)
    assert mip.ub_implied[mip.y_index].all() and not mip.lb_implied[mip.y_index].any()
    assert not (mip.lb_implied[mip.x_index].any() or mip.ub_implied[mip.x_index].any())
    assert mip.lb_implied[mip.copy_index].all() and mip.ub_implied[mip.copy_index].all()
    lean, z = solve_relaxation(mip)
    full, z_full = solve_relaxation(replace(mip, lb_implied=None, ub_implied=None))
    assert lean == full == "solved"
    assert z[mip.d_index] == pytest.approx(z_full[mip.d_index], rel=1e-7)
    # the bounds left out hold at the relaxed solution all the same
    assert np.all(z <= mip.ub + 1e-7) and np.all(z >= mip.lb - 1e-7)
