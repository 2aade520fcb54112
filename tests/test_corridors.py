"""Free-space corridors: box regions are free, maximal and cover everything; iris regions are
free and their coverage is what an independent recount finds; adjacency, segment clipping,
caching and input errors."""

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog

import arm2air_opt as ao
from arm2air_opt.corridors._corridors import (
    Corridors, corridors_from_boxes, corridors_from_halfspaces, coverage_sample, free_space_corridors,
)

from conftest import wall_scenario

MARGIN = 0.25


def _domain(scn):
    """Workspace x, y and the altitude corridor, cut to the box of the reachable spheroid
    |x - g| + |x - t| <= (N+1) r_max (its extent along axis k: sqrt(a^2 u_k^2 + b^2 (1 - u_k^2)))."""
    ws = scn.workspace
    lo, hi = np.array([ws.min[0], ws.min[1], ws.z_min]), np.array([ws.max[0], ws.max[1], ws.z_max])
    a = 0.5 * scn.n_hops * scn.r_max
    c = 0.5 * np.linalg.norm(scn.target - scn.gateway)
    u = (scn.target - scn.gateway) / (2 * c)
    half = np.sqrt(a**2 * u**2 + (a**2 - c**2) * (1 - u**2)) + 1e-3
    mid = 0.5 * (scn.gateway + scn.target)
    return np.clip(mid - half, lo, hi), np.clip(mid + half, lo, hi)


def _inflated_box_parts(scn, margin):
    lo = np.array([p.min for b in scn.buildings for p in b.parts]) - margin
    hi = np.array([p.max for b in scn.buildings for p in b.parts]) + margin
    return lo, hi


def _points_in_regions(corr, rng, per_region=40):
    """Uniform points inside every region (rejection from the region's bounding box)."""
    out = []
    for r in range(corr.n_regions):
        if corr.kind == "boxes":
            out.append(rng.uniform(corr.lo[r], corr.hi[r], size=(per_region, 3)))
            continue
        centre, radius = corr.chebyshev_center(r)
        got = []
        scale = 4.0 * radius + 1.0
        while sum(len(g) for g in got) < per_region:
            cand = centre + rng.uniform(-scale, scale, size=(4000, 3))
            inside = np.all(cand @ corr.A[r].T <= corr.b[r], axis=1)
            got.append(cand[inside])
            scale *= 1.5 if not inside.any() else 1.0
        out.append(np.concatenate(got)[:per_region])
    return np.concatenate(out)


# ---------------------------------------------------------------- boxes

@pytest.fixture(scope="module")
def box_maps():
    maps = [ao.generate_city(f, s) for f, s in [("uniform", 1), ("grid", 2), ("downtown", 3),
                                                 ("downtown", 4), ("highclutter", 30_000)]]
    return [(scn, free_space_corridors(scn, method="boxes", margin_m=MARGIN)) for scn in maps]


def test_box_regions_are_free_inside_the_domain_and_cover_everything(box_maps):
    rng = np.random.default_rng(1)
    for scn, corr in box_maps:
        assert corr.kind == "boxes" and corr.n_regions > 0 and corr.coverage == 1.0
        d_lo, d_hi = _domain(scn)
        assert np.all(corr.lo >= d_lo) and np.all(corr.hi <= d_hi)
        # exact: no region's interior meets an inflated part's interior (open intervals)
        p_lo, p_hi = _inflated_box_parts(scn, MARGIN)
        overlap = np.all((corr.lo[:, None] < p_hi[None]) & (p_lo[None] < corr.hi[:, None]), axis=2)
        assert not overlap.any()
        # sampled: random points, corners and centres are outside every inflated building
        unit = np.array(list(itertools.product([0, 1], repeat=3)))
        corners = corr.lo[:, None] + unit[None] * (corr.hi - corr.lo)[:, None]
        pts = np.concatenate([_points_in_regions(corr, rng), corners.reshape(-1, 3), 0.5 * (corr.lo + corr.hi)])
        assert np.all(scn.obstacles.building_containing(pts, grow=MARGIN - 1e-9) < 0)
        # an independent sample of free points (other seed) is covered entirely
        free = coverage_sample(scn, MARGIN, n=5000, seed=99)
        assert len(free) > 1000 and corr.contains(free).any(axis=1).all()
        # so is the fixed-seed sample that defines coverage, which the build no longer draws
        assert corr.contains(coverage_sample(scn, MARGIN)).any(axis=1).all()


def test_box_regions_are_maximal_distinct_and_none_contains_another(box_maps):
    for scn, corr in box_maps[:3]:
        d_lo, d_hi = _domain(scn)
        p_lo, p_hi = _inflated_box_parts(scn, MARGIN)
        eps = 1e-6
        for r in range(corr.n_regions):
            for k, side in itertools.product(range(3), (0, 1)):
                lo, hi = corr.lo[r].copy(), corr.hi[r].copy()
                if side == 0:
                    if lo[k] <= d_lo[k]:
                        continue
                    lo[k], hi[k] = lo[k] - eps, lo[k]
                else:
                    if hi[k] >= d_hi[k]:
                        continue
                    lo[k], hi[k] = hi[k], hi[k] + eps
                # the thin slab beyond this face meets an inflated part: the face cannot move
                assert np.any(np.all((lo < p_hi) & (p_lo < hi), axis=1)), (r, k, side)
        lo, hi = corr.lo, corr.hi
        inside = np.all((lo[None] <= lo[:, None]) & (hi[:, None] <= hi[None]), axis=2)
        np.fill_diagonal(inside, False)
        assert not inside.any()
        vol = np.prod(hi - lo, axis=1)
        assert np.all(np.diff(vol) <= 0)  # largest first


def test_wall_has_four_street_boxes_in_closed_form():
    scn = wall_scenario()
    corr = free_space_corridors(scn, method="boxes", margin_m=MARGIN)
    (x0, y0, _), (x1, y1, _) = _domain(scn)   # the reach box cuts y (to about 8.7..81.3), not x
    assert (x0, x1) == (0.0, 90.0) and 5 < y0 < 10 and 80 < y1 < 85
    want = {  # the wall (x 40..50, y 30..60, taller than the corridor) grown by 0.25 m
        ((0.0, y0, 3.0), (39.75, y1, 10.0)), ((50.25, y0, 3.0), (90.0, y1, 10.0)),
        ((0.0, y0, 3.0), (90.0, 29.75, 10.0)), ((0.0, 60.25, 3.0), (90.0, y1, 10.0)),
    }
    got = {(tuple(lo), tuple(hi)) for lo, hi in zip(corr.lo.tolist(), corr.hi.tolist())}
    assert got == want
    along_y = corr.hi[:, 1] - corr.lo[:, 1] == y1 - y0  # the strips beside the wall
    # each strip crosses both perpendicular ones; the two parallel strips are apart
    assert np.array_equal(corr.adjacent, (along_y[:, None] != along_y[None]) | np.eye(4, dtype=bool))
    # the straight gateway-target hop crosses the wall: no single region holds both ends
    g_in, t_in = set(corr.containing(scn.gateway)), set(corr.containing(scn.target))
    assert g_in and t_in and not g_in & t_in
    (touch,) = corr.regions_touching(scn.gateway[None], scn.target[None])
    assert set(touch.tolist()) == set(np.flatnonzero(along_y).tolist())


def test_a_low_building_leaves_a_box_above_it_and_points_near_walls_are_in_no_region():
    low = ao.Building.box([40.0, 30.0, 0.0], [50.0, 60.0, 6.0], "low")
    scn = wall_scenario(buildings=(low,))
    corr = free_space_corridors(scn, method="boxes", margin_m=MARGIN)
    above = corr.containing([45.0, 45.0, 8.0])
    assert len(above) and np.all(corr.lo[above][:, 2] == 6.25)
    assert corr.containing([45.0, 45.0, 6.1]).size == 0  # within the margin of the roof
    # the straight hop over the roof at z = 8 lies in one region
    (touch,) = corr.regions_touching([[5.0, 45.0, 8.0]], [[85.0, 45.0, 8.0]])
    assert any(np.all(corr.contains([[5.0, 45.0, 8.0], [85.0, 45.0, 8.0]])[:, r]) for r in touch)


def test_a_wall_across_the_map_leaves_two_regions_that_do_not_meet():
    across = ao.Building.box([40.0, -1.0, 0.0], [50.0, 91.0, 20.0], "across")
    scn = wall_scenario(buildings=(across,), workspace=ao.Workspace([0, -1, 0], [90, 91, 16], 3.0, 10.0))
    corr = free_space_corridors(scn, margin_m=MARGIN)
    assert corr.n_regions == 2 and not corr.adjacent[0, 1] and corr.coverage == 1.0
    assert len(corr.containing(scn.gateway)) == len(corr.containing(scn.target)) == 1


def test_empty_and_full_free_space():
    empty_city = wall_scenario(buildings=())
    corr = free_space_corridors(empty_city, margin_m=MARGIN)
    assert corr.n_regions == 1 and corr.coverage == 1.0
    d_lo, d_hi = _domain(empty_city)
    assert corr.lo[0].tolist() == d_lo.tolist() and corr.hi[0].tolist() == d_hi.tolist()
    lid = ao.Building.box([-1.0, -1.0, 2.0], [91.0, 91.0, 20.0], "lid")  # the corridor is all inside it
    blocked = wall_scenario(buildings=(lid,), gateway=[5.0, 45.0, 1.0], target=[85.0, 45.0, 1.0])
    corr = free_space_corridors(blocked, margin_m=MARGIN)
    assert corr.n_regions == 0 and corr.adjacent.shape == (0, 0) and corr.coverage == 1.0  # vacuous
    assert corr.contains(np.zeros((4, 3))).shape == (4, 0)
    assert corr.regions_touching([[0, 0, 0]], [[1, 1, 1]])[0].size == 0


def test_box_adjacency_is_symmetric_and_equals_brute_force_and_the_lp_path(box_maps):
    for scn, corr in box_maps[:2]:
        adj = corr.adjacent
        assert np.array_equal(adj, adj.T) and np.all(np.diag(adj))
        n = corr.n_regions
        brute = np.zeros((n, n), dtype=bool)
        for r in range(n):
            for s in range(n):
                brute[r, s] = all(max(corr.lo[r][k], corr.lo[s][k]) <= min(corr.hi[r][k], corr.hi[s][k])
                                  for k in range(3))
        assert np.array_equal(adj, brute)
        general = corridors_from_halfspaces([(corr.A[r], corr.b[r]) for r in range(n)])
        assert np.array_equal(general.adjacent, adj)
        assert general.kind == "iris" and np.isnan(general.coverage)


def test_l_shaped_two_box_corridor_by_hand():
    corr = corridors_from_boxes([[0, 0, 0], [0, 0, 0]], [[10, 2, 5], [2, 20, 5]])  # legs along x and y
    assert corr.n_regions == 2 and corr.adjacent.all() and np.isnan(corr.coverage)
    assert corr.contains([[1.0, 1.0, 1.0], [9.0, 1.0, 1.0], [1.0, 15.0, 1.0], [5.0, 15.0, 1.0]]).tolist() == [
        [True, True], [True, False], [False, True], [False, False]]
    # a hop from one leg's end to the other's is not free; via the corner it is, hop by hop
    assert not corr.contains([[9.0, 1.0, 1.0], [1.0, 15.0, 1.0]]).all(axis=0).any()
    apart = corridors_from_boxes([[0, 0, 0], [0, 3, 0]], [[10, 2, 5], [2, 20, 5]])
    assert not apart.adjacent[0, 1]
    touching = corridors_from_boxes([[0, 0, 0], [0, 2, 0]], [[10, 2, 5], [2, 20, 5]])
    assert touching.adjacent[0, 1]  # shared face y = 2 counts
    centre, radius = corr.chebyshev_center(0)
    assert radius == pytest.approx(1.0) and centre[1] == pytest.approx(1.0)
    assert corr.containing([1.0, 1.0, 1.0]).tolist() == [0, 1] and corr.containing([50, 50, 1]).size == 0


def test_chebyshev_center_is_the_largest_inscribed_ball(box_maps):
    _, corr = box_maps[0]
    for r in range(0, corr.n_regions, 7):
        centre, radius = corr.chebyshev_center(r)
        assert radius == pytest.approx(0.5 * np.min(corr.hi[r] - corr.lo[r]), abs=1e-7)
        assert np.all(centre - radius >= corr.lo[r] - 1e-7) and np.all(centre + radius <= corr.hi[r] + 1e-7)


def test_contains_batched_equals_looped(box_maps):
    scn, corr = box_maps[2]
    pts = np.random.default_rng(3).uniform(*_domain(scn), size=(300, 3))
    looped = np.array([[np.all(corr.A[r] @ p <= corr.b[r] + 1e-9) for r in range(corr.n_regions)]
                       for p in pts])
    assert np.array_equal(corr.contains(pts), looped)
    general = corridors_from_halfspaces([(corr.A[r], corr.b[r]) for r in range(corr.n_regions)])
    assert np.array_equal(general.contains(pts), looped)


def test_max_regions_keeps_the_largest_and_measures_the_loss(box_maps):
    scn, full = box_maps[4]
    capped = free_space_corridors(scn, method="boxes", margin_m=MARGIN, max_regions=10)
    assert capped.n_regions == 10
    assert np.array_equal(capped.lo, full.lo[:10]) and np.array_equal(capped.hi, full.hi[:10])
    recount = capped.contains(coverage_sample(scn, MARGIN)).any(axis=1).mean()
    assert capped.coverage == pytest.approx(recount) and capped.coverage < 1.0


# ---------------------------------------------------------------- segments

def test_regions_touching_closed_form_cases():
    corr = corridors_from_boxes([[0, 0, 0]], [[1, 1, 1]])
    starts = [[-1, 0.5, 0.5], [0, 2, 0.5], [1, 0.2, 0.5], [0.5, 0.5, 0.5], [2, 2, 2], [1, 0.5, 0.5]]
    ends = [[2, 0.5, 0.5], [2, 0, 0.5], [1, 0.8, 0.5], [0.5, 0.5, 0.5], [3, 3, 3], [2, 0.5, 0.5]]
    # through; a corner only; along a face; a point inside; outside; leaving from a face
    assert corr.touching_mask(starts, ends)[:, 0].tolist() == [True, False, True, True, False, False]


def _slab_overlap(lo, hi, p, q) -> bool:
    """Does the segment p-q run inside the closed box [lo, hi] over positive length?"""
    d = q - p
    t0, t1 = 0.0, 1.0
    for k in range(3):
        if d[k] == 0.0:
            if not lo[k] <= p[k] <= hi[k]:
                return False
        else:
            a, c = (lo[k] - p[k]) / d[k], (hi[k] - p[k]) / d[k]
            t0, t1 = max(t0, min(a, c)), min(t1, max(a, c))
    return t0 < t1


def _dense_touching(corr, p, q, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return corr.contains(p + s * (q - p), tol=0.0).any(axis=0)


@pytest.mark.parametrize("which", [0, 4])
def test_regions_touching_agrees_with_dense_sampling(box_maps, which):
    scn, corr = box_maps[which]
    rng = np.random.default_rng(4)
    d_lo, d_hi = _domain(scn)
    starts = rng.uniform(d_lo, d_hi, size=(60, 3))
    ends = starts + rng.normal(0.0, 15.0, size=(60, 3))
    touching = corr.touching_mask(starts, ends)
    # oracle: per-axis slab intervals of each box, written apart from the Cyrus-Beck clipping
    expected = [[r for r in range(corr.n_regions) if _slab_overlap(corr.lo[r], corr.hi[r], p, q)]
                for p, q in zip(starts, ends)]
    assert [t.tolist() for t in corr.regions_touching(starts, ends)] == expected
    assert [np.flatnonzero(t).tolist() for t in touching] == expected
    for i, (p, q) in enumerate(zip(starts, ends)):
        sampled = _dense_touching(corr, p, q, 2001)
        assert not np.any(sampled & ~touching[i])
        for r in np.flatnonzero(touching[i] & ~sampled):  # a short overlap: look closer
            fine = corridors_from_boxes(corr.lo[r : r + 1], corr.hi[r : r + 1])
            assert _dense_touching(fine, p, q, 400_001)[0], (i, r)


# ---------------------------------------------------------------- iris

def _polytope_city() -> ao.Scenario:
    """Rotated, tapered towers (ConvexPolytope parts), some lower than the corridor top."""
    rng = np.random.default_rng(5)
    buildings = []
    for i, (cx, cy) in enumerate(itertools.product([15.0, 30.0, 45.0], [15.0, 30.0, 45.0])):
        theta = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        half = rng.uniform(2.5, 5.0, size=2)
        foot = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half @ rot.T
        height = 14.0 if i % 3 else 6.0
        base = np.column_stack([foot + [cx, cy], np.zeros(4)])
        top = np.column_stack([0.6 * foot + [cx, cy], np.full(4, height)])
        buildings.append(ao.Building((ao.ConvexPolytope(np.vstack([base, top])),), f"t{i}"))
    buildings.append(ao.Building.box([52.0, 20.0, 0.0], [56.0, 40.0, 12.0], "box"))
    return ao.Scenario([2.0, 2.0, 5.0], [58.0, 58.0, 5.0], tuple(buildings),
                       ao.Workspace([0, 0, 0], [60, 60, 16], 3.0, 10.0), 7, 13.5, 1.5,
                       ao.ChannelModel.paper(13.5))


@pytest.fixture(scope="module")
def iris_map():
    pytest.importorskip("pydrake", reason="the iris method needs pydrake")
    scn = _polytope_city()
    return scn, free_space_corridors(scn, margin_m=MARGIN, max_regions=30)


def _max_depth(a_r, b_r, a_o, b_o) -> float:
    """Deepest t with a point in region r and t inside every face of obstacle o (LP)."""
    res = linprog([0, 0, 0, -1], A_ub=np.vstack([np.column_stack([a_r, np.zeros(len(b_r))]),
                                                np.column_stack([a_o, np.ones(len(b_o))])]),
                  b_ub=np.concatenate([b_r, b_o]), bounds=[(None, None)] * 3 + [(None, 1e3)], method="highs")
    return -np.inf if res.status == 2 else float(res.x[3])


def test_iris_regions_contain_no_obstacle_point(iris_map):
    scn, corr = iris_map
    assert corr.kind == "iris" and corr.lo is None and 5 <= corr.n_regions <= 30
    parts = [p for b in scn.buildings for p in b.parts]
    assert any(isinstance(p, ao.ConvexPolytope) for p in parts)
    for r in range(corr.n_regions):
        for part in parts:
            a, b = part.halfspaces
            assert _max_depth(corr.A[r], corr.b[r], a, b + MARGIN) <= 1e-7, (r, part)
    pts = _points_in_regions(corr, np.random.default_rng(6))
    assert np.all(scn.obstacles.building_containing(pts, grow=MARGIN - 1e-6) < 0)
    d_lo, d_hi = _domain(scn)
    assert np.all(pts >= d_lo - 1e-9) and np.all(pts <= d_hi + 1e-9)


def test_iris_coverage_matches_an_independent_recount(iris_map):
    scn, corr = iris_map
    assert corr.coverage >= 0.95 or corr.n_regions == 30
    sample = coverage_sample(scn, MARGIN)
    looped = np.mean([any(np.all(corr.A[r] @ p <= corr.b[r] + 1e-9) for r in range(corr.n_regions))
                      for p in sample[:4000]])
    batched = corr.contains(sample[:4000]).any(axis=1).mean()
    assert looped == batched
    assert corr.coverage == pytest.approx(corr.contains(sample).any(axis=1).mean())
    other = coverage_sample(scn, MARGIN, n=20_000, seed=7)  # fresh points: within 4 sigma
    fresh = corr.contains(other).any(axis=1).mean()
    sigma = np.sqrt(corr.coverage * (1 - corr.coverage) / len(other)) + 1e-3
    assert abs(fresh - corr.coverage) < 4 * sigma


def test_iris_adjacency_equals_brute_force_lp(iris_map):
    _, corr = iris_map
    n = corr.n_regions
    assert np.array_equal(corr.adjacent, corr.adjacent.T) and np.all(np.diag(corr.adjacent))
    for r, s in itertools.combinations(range(n), 2):
        depth = _max_depth(corr.A[r], corr.b[r], corr.A[s], corr.b[s])
        if abs(depth) > 1e-5:  # clearly overlapping or clearly apart
            assert corr.adjacent[r, s] == (depth > 0), (r, s, depth)
    assert corr.adjacent.sum() > n  # the regions form a connected-ish cover, not islands


def test_iris_regions_touching_agrees_with_dense_sampling(iris_map):
    scn, corr = iris_map
    rng = np.random.default_rng(8)
    starts = rng.uniform(*_domain(scn), size=(25, 3))
    ends = starts + rng.normal(0.0, 12.0, size=(25, 3))
    touching = corr.touching_mask(starts, ends)
    for i, (p, q) in enumerate(zip(starts, ends)):
        sampled = _dense_touching(corr, p, q, 4001)
        assert not np.any(sampled & ~touching[i])
        for r in np.flatnonzero(touching[i] & ~sampled):
            one = corridors_from_halfspaces([(corr.A[r], corr.b[r])])
            assert _dense_touching(one, p, q, 400_001)[0], (i, r)


def test_iris_works_on_box_maps_and_auto_picks_by_part_type(iris_map):
    scn, corr = iris_map
    assert free_space_corridors(scn, method="auto", margin_m=MARGIN, max_regions=30) is corr
    wall = wall_scenario()
    assert free_space_corridors(wall).kind == "boxes"
    via_iris = free_space_corridors(wall, method="iris", margin_m=MARGIN, max_regions=8)
    assert via_iris.kind == "iris" and via_iris.coverage > 0.9


# ---------------------------------------------------------------- caching and errors

def test_caching_returns_the_same_object():
    scn = wall_scenario()
    a = free_space_corridors(scn, method="boxes", margin_m=MARGIN)
    assert free_space_corridors(scn, method="boxes", margin_m=MARGIN) is a
    assert free_space_corridors(scn, method="auto", margin_m=MARGIN) is a
    assert free_space_corridors(scn, method="boxes", margin_m=0.5) is not a
    assert free_space_corridors(wall_scenario(), method="boxes", margin_m=MARGIN) is not a  # per object


def test_iris_with_an_explicit_rng_is_not_cached(iris_map):
    scn, corr = iris_map
    fresh = free_space_corridors(scn, margin_m=MARGIN, max_regions=3, rng=np.random.default_rng(0))
    again = free_space_corridors(scn, margin_m=MARGIN, max_regions=3, rng=np.random.default_rng(0))
    assert fresh is not again and np.array_equal(fresh.b, again.b)  # same rng state, same regions


@pytest.mark.parametrize("kwargs, field", [
    (dict(margin_m=-0.1), "margin_m"), (dict(margin_m=float("nan")), "margin_m"),
    (dict(method="voronoi"), "method"), (dict(max_regions=0), "max_regions"),
    (dict(max_regions=2.5), "max_regions"), (dict(coverage_target=1.5), "coverage_target"),
    (dict(rng=42), "rng"),
])
def test_bad_builder_inputs_name_the_field(kwargs, field):
    with pytest.raises(ao.InputError) as err:
        free_space_corridors(wall_scenario(), **kwargs)
    assert err.value.field == field


def test_boxes_refuse_polytope_parts():
    with pytest.raises(ao.InputError) as err:
        free_space_corridors(_polytope_city(), method="boxes")
    assert err.value.field == "method" and "parts[0]" in str(err.value)


def test_bad_corridor_fields_name_the_field():
    good = corridors_from_boxes([[0, 0, 0], [5, 0, 0]], [[1, 1, 1], [6, 1, 1]])
    fields = dict(A=good.A, b=good.b, adjacent=good.adjacent, kind="boxes", margin_m=0.0,
                  lo=good.lo, hi=good.hi, coverage=1.0, build_time_s=0.0)
    cases = [
        (dict(adjacent=np.array([[True, True], [False, True]])), "adjacent"),
        (dict(adjacent=np.zeros((2, 2), dtype=bool)), "adjacent"),
        (dict(kind="voronoi"), "kind"), (dict(margin_m=-1.0), "margin_m"),
        (dict(coverage=1.5), "coverage"), (dict(lo=None), "lo"),
        (dict(A=2.0 * good.A), "A"), (dict(b=np.ones((3, 6))), "b"),
        (dict(hi=good.lo), "hi"), (dict(kind="iris"), "lo"), (dict(hi=good.hi + 1.0), "b"),
    ]
    for change, field in cases:
        with pytest.raises(ao.InputError) as err:
            Corridors(**{**fields, **change})
        assert err.value.field == field, change
    with pytest.raises(ao.InputError) as err:
        good.chebyshev_center(2)
    assert err.value.field == "r"
    with pytest.raises(ao.InputError) as err:
        good.touching_mask(np.zeros((2, 3)), np.zeros((3, 3)))
    assert err.value.field == "ends"
    with pytest.raises(ao.InputError) as err:
        corridors_from_boxes([[0, 0, 0]], [[1, 1]])
    assert err.value.field == "hi"
    with pytest.raises(ao.InputError) as err:
        corridors_from_halfspaces([(np.zeros((1, 3)), np.ones(1))])
    assert err.value.field == "regions[0].A"


def test_outputs_are_read_only(box_maps):
    _, corr = box_maps[0]
    for arr in (corr.A, corr.b, corr.adjacent, corr.lo, corr.hi):
        with pytest.raises(ValueError):
            arr[0] = 0


def test_endpoint_boxes_hold_their_endpoint_are_free_and_cannot_grow():
    from arm2air_opt.corridors._iris import _box_is_free, _endpoint_boxes, _inflated_polytopes

    scn = _polytope_city()
    boxes = _endpoint_boxes(scn, MARGIN, [])                  # no region holds either endpoint yet
    assert len(boxes) == 2
    d_lo, d_hi = _domain(scn)
    parts = _inflated_polytopes(scn, MARGIN, d_lo, d_hi)
    for (a, b), point in zip(boxes, (scn.gateway, scn.target)):
        assert np.all(a @ point <= b + 1e-12)
        for part in (p for bld in scn.buildings for p in bld.parts):
            pa, pb = part.halfspaces
            assert _max_depth(a, b, pa, pb + MARGIN) <= 1e-7
        hi, lo = b[:3], -b[3:]
        for axis in range(3):                                  # each face is at the domain or blocked
            for side, limit in ((1, d_hi[axis]), (0, d_lo[axis])):
                bound = hi[axis] if side else lo[axis]
                if abs(bound - limit) > 1e-9:
                    l2, h2 = lo.copy(), hi.copy()
                    (h2 if side else l2)[axis] += 0.01 if side else -0.01
                    assert not _box_is_free(l2, h2, parts), (axis, side)
    # Endpoints that a region already holds get no box.
    assert _endpoint_boxes(scn, MARGIN, boxes) == []


def test_a_shipped_city_with_an_endpoint_iris_misses_solves():
    # Delft's gateway sits on the corridor floor beside low buildings that Iris does not
    # separate; the endpoint box gives its first hop a region.
    pytest.importorskip("pydrake", reason="the iris method needs pydrake")
    scn = ao.import_cityjson(ao.shipped_city("delft"))
    corr = free_space_corridors(scn, method="iris")
    assert len(corr.containing(scn.gateway)) > 0 and len(corr.containing(scn.target)) > 0
    res = ao.solve(scn, warm_start=ao.CoarseChainStart(), time_limit=120)
    assert res.feasible, res.message
