"""The tiled box decomposition (cities too large for one exact grid): its boxes are free,
maximal and cover the free space the single grid covers; adjacency is the boxes' overlap; the
default builder falls back to it by itself above the grid cap (lowered here, so that small
maps stand in for big ones), records which ran, and a city that used to be refused solves."""

import itertools

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_opt.corridors import _boxes
from arm2air_opt.corridors._boxes import _free_boxes, _inflated_boxes
from arm2air_opt.corridors._corridors import Corridors, coverage_sample, free_space_corridors
from arm2air_opt.corridors._regions import _domain, _in_any_box
from arm2air_opt.corridors._tiles import _ORDERS, _regrow, _tiles, box_decomposition, grid_cells, tiled_free_boxes

MARGIN = 0.25
TILE_CELLS = 300        # small tiles: a map of ~30 parts (60,000 grid cells) is cut into dozens


@pytest.fixture(scope="module")
def maps():
    """(scenario, domain lo, hi, inflated parts lo, hi) of three box cities."""
    out = []
    for family, seed in [("downtown", 3), ("grid", 2), ("highclutter", 30_000)]:
        scn = ao.generate_city(family, seed)
        d_lo, d_hi = _domain(scn)
        out.append((scn, d_lo, d_hi, *_inflated_boxes(scn, MARGIN, d_lo, d_hi)))
    return out


@pytest.fixture(scope="module")
def tiled(maps):
    return [tiled_free_boxes(d_lo, d_hi, p_lo, p_hi, tile_cells=TILE_CELLS) for _, d_lo, d_hi, p_lo, p_hi in maps]


def test_the_map_is_cut_into_small_tiles_that_partition_the_domain(maps):
    _, d_lo, d_hi, p_lo, p_hi = maps[0]
    tiles = list(_tiles(d_lo, d_hi, p_lo, p_hi, TILE_CELLS, None))
    assert len(tiles) > 10
    vol = sum(np.prod(hi - lo) for lo, hi, _ in tiles)
    assert vol == pytest.approx(np.prod(d_hi - d_lo), rel=1e-12)
    for lo, hi, idx in tiles:
        assert grid_cells(lo, hi, p_lo[idx], p_hi[idx]) <= TILE_CELLS or len(idx) <= 1
        # the parts given to a tile are exactly those meeting its interior
        meets = np.all((p_lo < hi) & (p_hi > lo), axis=1)
        assert set(np.flatnonzero(meets)) == set(idx)


def test_tiled_boxes_are_free_maximal_and_none_contains_another(maps, tiled):
    for (_, d_lo, d_hi, p_lo, p_hi), (lo, hi) in zip(maps, tiled):
        assert len(lo) > 0 and np.all(hi > lo)
        assert np.all(lo >= d_lo - 1e-12) and np.all(hi <= d_hi + 1e-12)
        # free: no box interior meets an inflated part's interior (beyond the grid's 1e-9 merge)
        overlap = np.all((lo[:, None] < p_hi[None] - 1e-9) & (p_lo[None] < hi[:, None] - 1e-9), axis=2)
        assert not overlap.any()
        # maximal: a thin slab beyond any face inside the domain meets a part
        eps = 1e-6
        for r, k, side in itertools.product(range(len(lo)), range(3), (0, 1)):
            s_lo, s_hi = lo[r].copy(), hi[r].copy()
            if side == 0:
                if s_lo[k] <= d_lo[k]:
                    continue
                s_lo[k], s_hi[k] = s_lo[k] - eps, s_lo[k]
            else:
                if s_hi[k] >= d_hi[k]:
                    continue
                s_lo[k], s_hi[k] = s_hi[k], s_hi[k] + eps
            assert np.any(np.all((s_lo < p_hi) & (p_lo < s_hi), axis=1)), (r, k, side)
        # regrowing changes nothing, in either order
        for order in _ORDERS:
            g_lo, g_hi = _regrow(lo, hi, p_lo, p_hi, d_lo, d_hi, order)
            assert np.array_equal(g_lo, lo) and np.array_equal(g_hi, hi)
        inside = np.all((lo[None] <= lo[:, None]) & (hi[:, None] <= hi[None]), axis=2)
        np.fill_diagonal(inside, False)
        assert not inside.any()
        assert np.all(np.diff(np.prod(hi - lo, axis=1)) <= 0)     # largest first


def test_tiles_cover_the_free_space_the_single_grid_covers(maps, tiled):
    rng = np.random.default_rng(5)
    for (scn, d_lo, d_hi, p_lo, p_hi), (lo, hi) in zip(maps, tiled):
        g_lo, g_hi = _free_boxes(d_lo, d_hi, p_lo, p_hi)
        # the same covered set: uniform points, and every box's corners and centre, are in the
        # union of the one exactly where they are in the union of the other
        unit = np.array(list(itertools.product([0, 1], repeat=3)))
        probes = [rng.uniform(d_lo, d_hi, size=(20_000, 3))]
        for b_lo, b_hi in ((lo, hi), (g_lo, g_hi)):
            probes += [(b_lo[:, None] + unit[None] * (b_hi - b_lo)[:, None]).reshape(-1, 3), 0.5 * (b_lo + b_hi)]
        pts = np.concatenate(probes)
        in_tiled = _in_any_box(pts, lo - 1e-9, hi + 1e-9, strict=False)
        in_grid = _in_any_box(pts, g_lo - 1e-9, g_hi + 1e-9, strict=False)
        assert np.array_equal(in_tiled, in_grid)
        # and the fixed-seed free sample is covered entirely
        free = coverage_sample(scn, MARGIN)
        assert len(free) > 1000 and _in_any_box(free, lo - 1e-9, hi + 1e-9, strict=False).all()
        # the regrowth keeps streets whole: not many more boxes than the single grid has
        assert len(lo) <= 1.5 * len(g_lo)


def test_the_point_in_boxes_test_equals_brute_force():
    rng = np.random.default_rng(2)
    lo = rng.uniform(0, 90, (400, 3))
    hi = lo + rng.uniform(0.1, 15, (400, 3))
    pts = np.concatenate([rng.uniform(0, 100, (5000, 3)), lo[:50], hi[50:100]])      # face points too
    for strict in (True, False):
        hit = (pts[:, None] > lo) & (pts[:, None] < hi) if strict else (pts[:, None] >= lo) & (pts[:, None] <= hi)
        assert np.array_equal(_in_any_box(pts, lo, hi, strict), np.all(hit, axis=2).any(axis=1))
    assert not _in_any_box(pts, np.zeros((0, 3)), np.zeros((0, 3)), strict=True).any()


@pytest.fixture
def low_cap(monkeypatch):
    """The exact grid's cap lowered so that a default-size map is 'too large' for it."""
    monkeypatch.setattr(_boxes, "_MAX_GRID_CELLS", 5_000)


def test_the_builder_falls_back_to_tiles_above_the_cap_and_measures_coverage(low_cap):
    scn = ao.generate_city("downtown", 4)
    d_lo, d_hi = _domain(scn)
    assert grid_cells(d_lo, d_hi, *_inflated_boxes(scn, MARGIN, d_lo, d_hi)) > _boxes._MAX_GRID_CELLS
    with pytest.raises(ao.InputError, match="grid cells"):          # the single grid refuses it...
        _free_boxes(d_lo, d_hi, *_inflated_boxes(scn, MARGIN, d_lo, d_hi))
    for method in ("auto", "boxes"):                                # ...the builder does not
        corr = free_space_corridors(scn, method=method, margin_m=MARGIN)
        assert corr.kind == "boxes" and corr.decomposition == "tiled"
        assert corr.coverage == pytest.approx(1.0, abs=1e-12)
        # adjacency: the closed boxes share a point (touching faces count), brute force
        lo, hi = corr.lo, corr.hi
        brute = [[bool(np.all(np.maximum(lo[r], lo[s]) <= np.minimum(hi[r], hi[s]) + 1e-9))
                  for s in range(corr.n_regions)] for r in range(corr.n_regions)]
        assert np.array_equal(corr.adjacent, np.array(brute))
    # a measured coverage: a capped tiled set reports the share it lost
    capped = free_space_corridors(scn, margin_m=MARGIN, max_regions=5)
    assert capped.decomposition == "tiled" and capped.n_regions == 5 and capped.coverage < 1.0


def test_under_the_cap_the_single_grid_runs_unchanged():
    scn = ao.generate_city("downtown", 3)
    corr = free_space_corridors(scn, margin_m=MARGIN)
    d_lo, d_hi = _domain(scn)
    lo, hi = _free_boxes(d_lo, d_hi, *_inflated_boxes(scn, MARGIN, d_lo, d_hi))
    assert corr.decomposition == "grid" and corr.coverage == 1.0
    assert np.array_equal(corr.lo, lo) and np.array_equal(corr.hi, hi)
    assert box_decomposition(d_lo, d_hi, *_inflated_boxes(scn, MARGIN, d_lo, d_hi))[2] == "grid"


def test_tiled_regions_stay_connected_like_the_grid(monkeypatch):
    """The region graph (touching faces adjacent) has as many components as the grid's."""
    from scipy.sparse.csgraph import connected_components

    scn = ao.generate_city("grid", 2)
    d_lo, d_hi = _domain(scn)
    g_lo, g_hi = _free_boxes(d_lo, d_hi, *_inflated_boxes(scn, MARGIN, d_lo, d_hi))
    grid_corr = ao.corridors_from_boxes(g_lo, g_hi, margin_m=MARGIN)
    monkeypatch.setattr(_boxes, "_MAX_GRID_CELLS", 1_000)
    tiled_corr = free_space_corridors(scn, margin_m=MARGIN)
    assert tiled_corr.decomposition == "tiled"
    assert connected_components(tiled_corr.adjacent)[0] == connected_components(grid_corr.adjacent)[0]


def test_empty_and_full_domains_tile_cleanly():
    d_lo, d_hi = np.zeros(3), np.array([10.0, 10.0, 5.0])
    lo, hi = tiled_free_boxes(d_lo, d_hi, np.zeros((0, 3)), np.zeros((0, 3)), tile_cells=1)
    assert np.array_equal(lo, [d_lo]) and np.array_equal(hi, [d_hi])
    lo, hi = tiled_free_boxes(d_lo, d_hi, d_lo[None] - 1, d_hi[None] + 1, tile_cells=1)
    assert lo.shape == (0, 3) and hi.shape == (0, 3)


def test_the_decomposition_field_is_checked():
    good = ao.corridors_from_boxes([[0, 0, 0]], [[1, 1, 1]])
    assert good.decomposition is None
    fields = dict(A=good.A, b=good.b, adjacent=good.adjacent, kind="boxes", margin_m=0.0, lo=good.lo, hi=good.hi,
                  coverage=1.0, build_time_s=0.0)
    assert Corridors(**fields, decomposition="tiled").decomposition == "tiled"
    for bad in ("iris", "voronoi", 3):
        with pytest.raises(ao.InputError) as err:
            Corridors(**fields, decomposition=bad)
        assert err.value.field == "decomposition"


def test_a_city_the_grid_refused_solves_and_says_how(low_cap):
    scn = ao.generate_city("downtown", 4)
    res = ao.solve(scn, time_limit=15, rng=0)
    rec = res.solver
    assert rec.corridor_kind == "boxes" and rec.corridor_decomposition == "tiled"
    assert rec.corridor_coverage == pytest.approx(1.0, abs=1e-12) and rec.regions > 0
    if res.status is ao.Status.TIMEOUT:
        assert rec.ran_out_in
    else:
        assert res.status in (ao.Status.OPTIMAL, ao.Status.FEASIBLE)
        assert ao.evaluate(scn, res.chain).feasible
    back = ao.Result.from_json(res.to_json()).solver
    assert back.corridor_decomposition == "tiled" and back.corridor_coverage == rec.corridor_coverage
