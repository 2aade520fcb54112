"""Collision checking, planning, and the source skeleton dataset."""

from __future__ import annotations

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_learn._arm_scenes import ArmScene, generate_arm_scene
from arm2air_learn._arms import load_arm
from arm2air_learn._motion import (ArmCollisionChecker, interpolate_waypoints, plan_motion, plan_scene_motion,
                                   point_box_distance, sample_configuration, segment_box_distance,
                                   segment_segment_distance)

pytest.importorskip("ompl", reason="ompl is not installed")
pytest.importorskip("pytorch_kinematics", reason="pytorch-kinematics (extra 'learn') is not installed")
from arm2air_learn._kinematics import joint_positions  # noqa: E402
from arm2air_learn._source import (PlannedArmSource, SkeletonSet, SkeletonSource,  # noqa: E402
                                   build_source_dataset)

_T = np.linspace(0.0, 1.0, 4001)


def _brute_segment_box(a, b, lo, hi):
    """Least distance of 4001 points spread along each segment (an upper bound)."""
    pts = a[None] + _T[:, None, None] * (b - a)[None]
    return point_box_distance(pts, lo[None], hi[None]).min(axis=0)


def test_segment_box_distance_matches_dense_sampling():
    rng = np.random.default_rng(0)
    m = 3000
    a, b = rng.normal(size=(m, 3)), rng.normal(size=(m, 3))
    lo = rng.normal(size=(m, 3)) * 0.5
    hi = lo + rng.uniform(0.01, 1.0, (m, 3))
    b[:50] = a[:50]  # points
    b[50:100, :2] = a[50:100, :2]  # axis-parallel segments
    a[100:150] = lo[100:150] + 0.5 * (hi[100:150] - lo[100:150])  # starting inside the box
    exact = segment_box_distance(a, b, lo, hi)
    brute = _brute_segment_box(a, b, lo, hi)
    step = np.linalg.norm(b - a, axis=1) / (len(_T) - 1)
    assert np.all(exact <= brute + 1e-12)
    assert np.all(brute - exact <= step + 1e-12)
    assert np.all(exact[100:150] == 0.0)
    # broadcasting: one segment against many boxes equals the loop
    looped = [segment_box_distance(a[0], b[0], lo[i], hi[i]) for i in range(20)]
    np.testing.assert_array_equal(segment_box_distance(a[0], b[0], lo[:20], hi[:20]), looped)


def test_segment_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(1)
    m = 400
    p1, q1, p2, q2 = (rng.normal(size=(m, 3)) for _ in range(4))
    q1[:40] = p1[:40]  # a point against a segment
    q2[40:80] = p2[40:80]
    q1[80:100], q2[80:100] = p1[80:100], p2[80:100]  # two points
    q2[100:150] = p2[100:150] + (q1[100:150] - p1[100:150]) * 0.7  # parallel
    exact = segment_segment_distance(p1, q1, p2, q2)
    s = np.linspace(0.0, 1.0, 401)
    a = p1[None] + s[:, None, None] * (q1 - p1)[None]  # (401, m, 3)
    b = p2[None] + s[:, None, None] * (q2 - p2)[None]
    brute = np.full(m, np.inf)
    for i in range(len(s)):
        brute = np.minimum(brute, np.linalg.norm(a[i][None] - b, axis=2).min(axis=0))
    tol = (np.linalg.norm(q1 - p1, axis=1) + np.linalg.norm(q2 - p2, axis=1)) / 400
    assert np.all(exact <= brute + 1e-12) and np.all(brute - exact <= tol + 1e-12)


def _brute_in_collision(checker: ArmCollisionChecker, q: np.ndarray) -> np.ndarray:
    """Capsules against boxes and the floor by points spread along every moving segment
    (pytorch-kinematics skeleton), self-collision by the same sampling."""
    p = joint_positions(checker.arm, q)  # (B, K, 3)
    s = np.linspace(0.0, 1.0, 201)[:, None, None]
    out = np.zeros(len(q), bool)
    for k, r in zip(checker.moving, checker.radius):
        pts = p[:, k] + s * (p[:, k + 1] - p[:, k])  # (201, B, 3)
        for lo, hi in zip(checker.lo, checker.hi):
            out |= point_box_distance(pts, lo, hi).min(axis=0) <= r
        out |= pts[..., 2].min(axis=0) <= checker.floor_z + r
    s = s[::4]  # 51 points a segment for the pairwise test
    for i, j in checker.self_pairs:
        a = p[:, i] + s * (p[:, i + 1] - p[:, i])
        b = p[:, j] + s * (p[:, j + 1] - p[:, j])
        d = np.linalg.norm(a[:, None] - b[None], axis=3).min(axis=(0, 1))
        out |= d <= checker.arm.link_radius[i] + checker.arm.link_radius[j]
    return out


@pytest.mark.parametrize("name,kind", [("panda", "cubby"), ("ur5", "cabinet"), ("panda", "table_clutter")])
def test_collision_checker_agrees_with_brute_force(name, kind):
    arm = load_arm(name)
    scene = generate_arm_scene(kind, np.random.default_rng(5))
    checker = ArmCollisionChecker(arm, scene)
    lo, hi = arm.planning_limits()
    q = np.random.default_rng(6).uniform(lo, hi, (200, arm.dof))
    fast, brute = checker.in_collision(q), _brute_in_collision(checker, q)
    gap = checker.clearance(q)
    clear = np.abs(gap) > 5e-3  # sampling decides the same away from grazing contact
    assert clear.mean() > 0.9
    np.testing.assert_array_equal(fast[clear], brute[clear])
    assert 0.05 < fast.mean() < 0.98  # the scene matters, but not everywhere
    np.testing.assert_array_equal(fast, gap <= 0.0)
    assert not ArmCollisionChecker(arm).in_collision(arm.home())[0]


def test_interpolation_keeps_vertices_and_count():
    v = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    w = interpolate_waypoints(v, 9)
    assert w.shape == (9, 2)
    assert any(np.array_equal(x, v[1]) for x in w) and np.array_equal(w[0], v[0]) and np.array_equal(w[-1], v[-1])
    on_first = (w[:, 1] == 0.0) & (w[:, 0] <= 1.0)
    on_second = (w[:, 0] == 1.0) & (w[:, 1] >= 0.0)
    assert np.all(on_first | on_second)
    # lengths 1 and 3 share the 6 inserted points as 1.5 and 4.5 -> 2 and 4 (largest remainder,
    # first on a tie): v0, two inserted, v1 lie on the first segment
    assert on_first.sum() == 4 and on_second.sum() == 6
    assert interpolate_waypoints(v, 2).shape == (2, 2)


def _scene_and_motion(seed=3):
    rng = np.random.default_rng(seed)
    scene = generate_arm_scene("cubby", rng)
    return scene, plan_scene_motion("panda", scene, rng, waypoints=20)


def test_planned_motion_is_collision_free_by_an_independent_recheck():
    scene, res = _scene_and_motion()
    assert res.status == "ok", res
    assert res.path.shape == (20, 7) and res.start_region != res.goal_region
    checker = ArmCollisionChecker("panda", scene)
    assert not np.any(_brute_in_collision(checker, res.path))
    # the straight segments between waypoints, 12 configurations each
    s = np.linspace(0.0, 1.0, 12)[:, None, None]
    between = (res.path[:-1][None] + s * (res.path[1:] - res.path[:-1])[None]).reshape(-1, 7)
    assert not np.any(_brute_in_collision(checker, between))
    # start and goal flanges lie in their regions
    names = list(scene.region_names)
    flange = joint_positions("panda", res.path[[0, -1]])[:, -1]
    for point, region in zip(flange, (res.start_region, res.goal_region)):
        i = names.index(region)
        assert np.all(point >= scene.region_lo[i]) and np.all(point <= scene.region_hi[i])


def test_planning_is_reproducible_and_failures_are_outcomes():
    scene = generate_arm_scene("shelf", np.random.default_rng(8))
    checker = ArmCollisionChecker("ur5", scene)
    rng = np.random.default_rng(9)
    start = sample_configuration(checker, scene.region_lo[0], scene.region_hi[0], rng)
    goal = sample_configuration(checker, scene.region_lo[-1], scene.region_hi[-1], rng)
    assert start is not None and goal is not None
    a = plan_motion(checker, start, goal, seed=17, waypoints=12)
    plan_motion(checker, goal, start, seed=5)  # other queries in between change nothing
    b = plan_motion(checker, start, goal, seed=17, waypoints=12)
    assert a.status == "ok" and np.array_equal(a.path, b.path)
    # failures come back as statuses, never as exceptions
    hit = np.zeros(6)
    hit[1] = -np.pi / 2  # upper arm straight up
    hit[2] = np.pi  # forearm folded onto it
    assert checker.in_collision(hit)[0]
    assert plan_motion(checker, hit, goal, seed=1).status == "invalid_start"
    assert plan_motion(checker, start, hit, seed=1).status == "invalid_goal"
    # a budget of one check: the start's own validity check spends it before the first sample
    out = plan_motion(checker, start, goal, seed=1, max_checks=1, resolution=0.04)
    assert out.status == "no_path" and not out.ok and out.path.shape == (0, 6) and out.vertices == 0
    assert out.checks >= 1                                  # the budget ended it, not the time limit
    # any path from start to goal checks at least its max-norm length / resolution configurations
    assert out.checks < np.max(np.abs(goal - start)) / 0.04
    with pytest.raises(ao.InputError) as err:
        plan_motion(checker, start, goal, seed=1, planner="prm")
    assert err.value.field == "planner"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    return cache, build_source_dataset(40, seed=3, cache_dir=cache, workers=1, progress=False)


def test_dataset_is_deterministic_whatever_the_workers(tiny):
    _, one = tiny
    two = PlannedArmSource(workers=2).generate(40, 3)
    assert one.equal_arrays(two)
    other = PlannedArmSource().generate(40, 4)
    assert not np.array_equal(one.points, other.points)


def test_dataset_content(tiny):
    _, data = tiny
    assert len(data) == 40 and data.points.shape == (40, 9, 3) and data.points.dtype == np.float64
    assert data.arm_names == ("panda", "ur5")
    source = PlannedArmSource()
    assert isinstance(source, SkeletonSource) and source.name == "planned_arm"
    # the protocol's skeletons(n, rng): n skeletons from one draw of rng, the set generate() makes
    rng, twin = np.random.default_rng(11), np.random.default_rng(11)
    drawn = source.skeletons(5, rng)
    seed = int(twin.integers(0, 2**63 - 1))
    widest = max(load_arm(a).n_nodes for a in source.arms)  # shorter arms are padded to it
    assert isinstance(drawn, SkeletonSet) and len(drawn) == 5 and drawn.points.shape == (5, widest, 3)
    assert drawn.config["seed"] == seed and drawn.config["source"] == source.name
    assert rng.integers(0, 2**63 - 1) == twin.integers(0, 2**63 - 1)      # one draw taken, no more
    assert drawn.equal_arrays(source.generate(5, seed))
    for i in range(len(drawn)):
        arm = load_arm(drawn.arm_names[drawn.arm[i]])
        np.testing.assert_allclose(drawn.skeleton(i), joint_positions(arm, drawn.q[i, : arm.dof]), atol=1e-12)
    for i in range(len(data)):
        arm = load_arm(data.arm_names[data.arm[i]])
        k = arm.n_nodes
        assert data.n_nodes[i] == k
        q = data.q[i, : arm.dof]
        np.testing.assert_allclose(data.skeleton(i), joint_positions(arm, q), atol=1e-12)
        assert np.all(data.points[i, k:] == data.points[i, k - 1])  # padded with the flange
    # every skeleton's configuration is free in its own scene
    for s in np.unique(data.scene):
        rows = np.nonzero(data.scene == s)[0]
        lo, hi = data.scene_boxes(s)
        scene = ArmScene("stored", lo, hi, np.zeros((0, 3)), np.zeros((0, 3)), ())
        arm = load_arm(data.arm_names[data.arm[rows[0]]])
        assert not np.any(ArmCollisionChecker(arm, scene).in_collision(data.q[rows, : arm.dof]))
    assert np.array_equal(data.waypoint[:25], np.arange(25)) and np.all(data.motion[:25] == 0)
    st = data.stats
    assert st["skeletons"] == 40 and st["motions_planned"] >= 2 and data.config["seed"] == 3


def test_npz_round_trip_and_cache(tiny, tmp_path, monkeypatch):
    cache, data = tiny
    path = data.save(tmp_path / "set.npz")
    back = SkeletonSet.load(path)
    assert back.equal_arrays(data) and back.config == data.config and back.stats == data.stats
    assert (tmp_path / "set.json").is_file()
    with np.load(path, allow_pickle=False) as raw:  # nothing in the file needs pickle
        assert all(raw[name].dtype != object for name in raw.files)

    def no_planning(*args, **kwargs):
        raise AssertionError("the cached dataset should have been loaded")

    monkeypatch.setattr(PlannedArmSource, "generate", no_planning)
    again = build_source_dataset(40, seed=3, cache_dir=cache, workers=2, progress=False)
    assert again.equal_arrays(data)


def test_bad_inputs_name_the_field(tmp_path):
    cases = [
        (lambda: build_source_dataset(0, cache_dir=tmp_path), "n_skeletons"),
        (lambda: build_source_dataset(10, seed=-1, cache_dir=tmp_path), "seed"),
        (lambda: build_source_dataset(10, workers=0, cache_dir=tmp_path), "workers"),
        (lambda: PlannedArmSource(arms=("panda", "kuka")), "arms[1]"),
        (lambda: PlannedArmSource(scene_kinds=("kitchen",)), "scene_kinds[0]"),
        (lambda: PlannedArmSource(planner="prm"), "planner"),
        (lambda: PlannedArmSource(waypoints=1), "waypoints"),
        (lambda: PlannedArmSource().skeletons(0, np.random.default_rng(0)), "n"),
        (lambda: PlannedArmSource().skeletons(5, 7), "rng"),
        (lambda: SkeletonSet.load(tmp_path / "missing.npz"), "path"),
        (lambda: ArmCollisionChecker("abb"), "arm"),
    ]
    for call, field in cases:
        with pytest.raises(ao.InputError) as err:
            call()
        assert err.value.field == field
