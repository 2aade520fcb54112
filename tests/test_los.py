"""Line of sight: closed-form cases, the grazing convention, and agreement with an
independent method (trimesh ray casting against the building meshes)."""

import numpy as np
import pytest

import arm2air_opt as ao


def _blocked(scn, p, q):
    seg, _ = ao.segments_blocked(np.atleast_2d(p), np.atleast_2d(q), scn.obstacles)
    return np.isin(np.arange(len(np.atleast_2d(p))), seg)


@pytest.fixture
def cube_scenario():
    return ao.Scenario(
        gateway=[0.5, 0.5, 0.5], target=[9.5, 9.5, 0.5],
        buildings=(ao.Building.box([4.0, 4.0, 0.0], [6.0, 6.0, 2.0]),),
        workspace=ao.Workspace([0, 0, 0], [10, 10, 4], 0.5, 3.5),
        relays=1, r_max=20.0, d_safe=0.0, channel=ao.ChannelModel.paper(),
    )


def test_closed_form_cases(cube_scenario):
    scn = cube_scenario
    p = np.array([[0.0, 5.0, 1.0], [0.0, 5.0, 3.0], [0.0, 5.0, 1.0], [5.0, 5.0, 1.0], [5.0, 5.0, 1.0]])
    q = np.array([[10.0, 5.0, 1.0], [10.0, 5.0, 3.0], [3.9, 5.0, 1.0], [5.5, 5.5, 1.5], [5.0, 5.0, 1.0]])
    # through; above; stops short; inside; a point inside
    assert _blocked(scn, p, q).tolist() == [True, False, False, True, True]


def test_grazing_a_face_edge_or_vertex_keeps_line_of_sight(cube_scenario):
    scn = cube_scenario
    p = np.array([[0.0, 4.0, 1.0],    # along the face y = 4
                  [0.0, 5.0, 2.0],    # along the roof z = 2
                  [4.0, 0.0, 2.0],    # along the roof edge x = 4, z = 2
                  [2.0, 2.0, 0.0],    # through the corner (4, 4, 0) only... diagonal on the ground
                  [0.0, 6.0 - 0.5e-6, 1.0]])  # inside by less than the tolerance
    q = np.array([[10.0, 4.0, 1.0], [10.0, 5.0, 2.0], [4.0, 10.0, 2.0], [4.0, 4.0, 0.0], [10.0, 6.0 - 0.5e-6, 1.0]])
    assert not _blocked(scn, p, q).any()
    # ... while entering by more than the tolerance blocks
    assert _blocked(scn, [0.0, 6.0 - 1e-5, 1.0], [10.0, 6.0 - 1e-5, 1.0]).all()


def test_a_non_convex_building_blocks_through_either_part_only():
    l_shape = ao.Building((ao.Box([0, 0, 0], [2, 6, 5]), ao.Box([2, 0, 0], [6, 2, 5])), "L")
    scn = ao.Scenario([8, 8, 1], [9, 9, 1], (l_shape,), ao.Workspace([-1, -1, 0], [10, 10, 6], 0.5, 5.5),
                      1, 20.0, 0.0, ao.ChannelModel.paper())
    p = np.array([[1.0, -1.0, 1.0], [4.0, -1.0, 1.0], [4.0, 4.0, 1.0]])
    q = np.array([[1.0, 8.0, 1.0], [4.0, 1.0, 1.0], [5.0, 5.0, 1.0]])  # the notch (x>2, y>2) is free
    assert _blocked(scn, p, q).tolist() == [True, True, False]
    seg, bld = ao.segments_blocked(p, q, scn.obstacles)
    assert seg.tolist() == [0, 1] and bld.tolist() == [0, 0]  # one building, reported once


def test_polytope_building_matches_the_equivalent_box():
    lo, hi = np.array([3.0, 3.0, 0.0]), np.array([7.0, 5.0, 4.0])
    box = ao.Building.box(lo, hi)
    hull = ao.Building((ao.ConvexPolytope(ao.Box(lo, hi).vertices),))
    make = lambda b: ao.Scenario([0.5, 0.5, 1], [9.5, 9.5, 1], (b,), ao.Workspace([0, 0, 0], [10, 10, 6], 0.5, 5.5),
                                 1, 20.0, 0.0, ao.ChannelModel.paper())
    rng = np.random.default_rng(1)
    p, q = rng.uniform(0, 10, (2, 2000, 3))
    assert np.array_equal(_blocked(make(box), p, q), _blocked(make(hull), p, q))


def _trimesh_part(part):
    trimesh = pytest.importorskip("trimesh")
    if isinstance(part, ao.Box):
        return trimesh.creation.box(bounds=np.array([part.min, part.max]))
    return trimesh.convex.convex_hull(part.vertices)


def _polytope_city(seed: int) -> ao.Scenario:
    """Random rotated prisms and tetra-like hulls: general convex obstacles, not boxes."""
    rng = np.random.default_rng(seed)
    buildings = []
    for k in range(25):
        centre = rng.uniform(10, 80, 2)
        angle = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        foot = (rng.uniform(-5, 5, (6, 2)) @ rot.T) + centre
        h = rng.uniform(4, 18)
        top = foot if k % 2 else foot * 0.7 + 0.3 * centre  # straight or tapered prisms
        verts = np.vstack([np.c_[foot, np.zeros(6)], np.c_[top, np.full(6, h)]])
        buildings.append(ao.Building((ao.ConvexPolytope(verts),), f"p{k}"))
    ws = ao.Workspace([0, 0, 0], [90, 90, 20], 3, 12)
    free = [p for p in ([1, 1, 3], [89, 89, 3], [1, 89, 3], [89, 1, 3])
            if not any(b.contains(p) for b in buildings)]
    return ao.Scenario(free[0], free[1], tuple(buildings), ws, 7, 13.5, 1.5, ao.ChannelModel.paper())


def test_los_agrees_with_trimesh_ray_casting_on_12000_random_segments():
    trimesh = pytest.importorskip("trimesh")
    maps = [ao.generate_city("highclutter", 1), ao.generate_city("downtown", 2), ao.generate_city("grid", 3),
            _polytope_city(4)]
    rng = np.random.default_rng(2024)
    total = disagree = blocked_total = 0
    for scn in maps:
        parts = [_trimesh_part(part) for b in scn.buildings for part in b.parts]
        city = trimesh.util.concatenate(parts)
        ws = scn.workspace
        pts = rng.uniform(ws.min, ws.max, size=(12_000, 3))
        inside = np.zeros(len(pts), dtype=bool)
        for mesh in parts:  # trimesh's own containment, independent of ours
            inside |= mesh.contains(pts)
        pts = pts[~inside]
        n = (len(pts) // 2)
        n = min(n, 3000)
        p, q = pts[:n], pts[n: 2 * n]
        seg = q - p
        length = np.linalg.norm(seg, axis=1)
        locations, ray_idx, _ = city.ray.intersects_location(p, seg / length[:, None], multiple_hits=True)
        hit_dist = np.linalg.norm(locations - p[ray_idx], axis=1)
        theirs = np.zeros(n, dtype=bool)
        theirs[ray_idx[hit_dist < length[ray_idx]]] = True
        ours = _blocked(scn, p, q)
        total += n
        blocked_total += int(ours.sum())
        disagree += int((ours != theirs).sum())
    assert total >= 10_000
    assert 0.2 * total < blocked_total < 0.8 * total  # both outcomes well represented
    assert disagree == 0


@pytest.mark.parametrize("grow", [-1e-6, 0.0, 0.7])
def test_building_containing_matches_a_loop_over_every_part_and_face(grow):
    """The vectorised point test (face by face over surviving pairs) against the definition:
    the first building with a part whose every face, shifted by ``grow``, has the point
    strictly inside. Overlapping buildings make "first" matter."""
    scn = _polytope_city(5)
    rng = np.random.default_rng(2)
    pts = rng.uniform([0, 0, 0], [90, 90, 20], (3000, 3))
    parts = [(i, part) for i, bld in enumerate(scn.buildings) for part in bld.parts]
    expected = np.full(len(pts), -1)
    for m, x in enumerate(pts):
        for i, part in parts:
            a, b = part.halfspaces
            if np.all(a @ x < b + grow):
                expected[m] = i
                break
    found = scn.obstacles.building_containing(pts, grow=grow)
    assert np.array_equal(found, expected)
    assert 100 < np.count_nonzero(found >= 0) < len(pts)        # both outcomes are exercised
