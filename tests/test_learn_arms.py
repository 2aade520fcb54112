"""Arms, URDF files, forward kinematics and arm scenes of the source domain."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

import arm2air_opt as ao
from arm2air_learn._arm_scenes import BASE_CLEARANCE_M, SCENE_KINDS, ArmScene, generate_arm_scene, scene_point_cloud
from arm2air_learn._arms import ARMS, ArmSpec, arm_urdf, load_arm, urdf_path
from arm2air_learn._kinematics import dh_joint_positions

pk = pytest.importorskip("pytorch_kinematics", reason="pytorch-kinematics (extra 'learn') is not installed")
from arm2air_learn._kinematics import joint_positions  # noqa: E402


def _dh_reference(arm: ArmSpec, q: np.ndarray) -> np.ndarray:
    """Frame origins by the textbook DH products, one 4x4 matrix per row, looped."""
    def rx(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def rz(t):
        c, s = math.cos(t), math.sin(t)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def tx(x):
        m = np.eye(4)
        m[0, 3] = x
        return m

    def tz(z):
        m = np.eye(4)
        m[2, 3] = z
        return m

    t = np.eye(4)
    pts = [t[:3, 3]]
    for i in range(arm.dof):
        if arm.convention == "modified":  # Craig: RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(q_i) TransZ(d_i)
            t = t @ rx(arm.alpha[i]) @ tx(arm.a[i]) @ rz(q[i]) @ tz(arm.d[i])
        else:  # standard: RotZ(q_i) TransZ(d_i) TransX(a_i) RotX(alpha_i)
            t = t @ rz(q[i]) @ tz(arm.d[i]) @ tx(arm.a[i]) @ rx(arm.alpha[i])
        pts.append(t[:3, 3])
    flange = (t @ tz(arm.flange_d))[:3, 3]
    if arm.convention == "modified":
        pts.append(flange)
    else:
        pts[-1] = flange
    return np.array(pts)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_shipped_urdf_files_are_the_generated_text(name):
    assert urdf_path(name).read_text(encoding="utf-8") == arm_urdf(name)


@pytest.mark.parametrize("name", sorted(ARMS))
def test_pytorch_kinematics_matches_an_independent_dh_computation(name):
    arm = load_arm(name)
    rng = np.random.default_rng(11)
    q = rng.uniform(arm.lower, arm.upper, size=(64, arm.dof))
    got = joint_positions(arm, q)
    assert got.dtype == np.float64 and got.shape == (64, arm.n_nodes, 3)
    want = np.array([_dh_reference(arm, qi) for qi in q])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # the planner's numpy map, batched, equals both; a single configuration gives (K, 3)
    np.testing.assert_allclose(dh_joint_positions(arm, q), want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(joint_positions(arm, q[3]), got[3], rtol=0, atol=1e-15)


def test_zero_configurations_by_hand():
    panda = joint_positions("panda", np.zeros(7))
    # straight up 0.333 + 0.316 + 0.384, the 0.0825 elbow offsets cancel, then 0.088 out and
    # the 0.107 flange pointing down (alpha_6 = pi/2 turns z_7 to -z)
    np.testing.assert_allclose(panda[-1], [0.088, 0.0, 1.033 - 0.107], atol=1e-12)
    np.testing.assert_allclose(panda[4], [0.0825, 0.0, 0.649], atol=1e-12)
    ur5 = joint_positions("ur5", np.zeros(6))
    np.testing.assert_allclose(ur5[-1], [-0.425 - 0.39225, -0.10915 - 0.0823, 0.089159 - 0.09465], atol=1e-12)
    for pts in (panda, ur5):
        np.testing.assert_array_equal(pts[0], np.zeros(3))


def test_urdf_limits_and_joint_order_reach_pytorch_kinematics():
    for name, arm in ARMS.items():
        chain = pk.build_chain_from_urdf(arm_urdf(name).encode())
        assert chain.get_joint_parameter_names() == [f"{name}_joint{i + 1}" for i in range(arm.dof)]
        lo, hi = chain.get_joint_limits()
        np.testing.assert_allclose(lo, arm.lower, atol=1e-6)
        np.testing.assert_allclose(hi, arm.upper, atol=1e-6)
        assert set(arm.frame_names) <= set(chain.get_frame_names(exclude_fixed=False))


def test_skeleton_sizes_and_planning_ranges():
    assert load_arm("panda").n_nodes == 9 and load_arm("ur5").n_nodes == 7
    lo, hi = load_arm("ur5").planning_limits()
    np.testing.assert_array_equal(hi, np.full(6, math.pi))
    # a full turn of a joint leaves every skeleton point in place, so [-pi, pi] loses nothing
    q = np.random.default_rng(2).uniform(lo, hi, (8, 6))
    turned = q + np.array([2 * math.pi, 0, -2 * math.pi, 0, 2 * math.pi, 0])
    np.testing.assert_allclose(dh_joint_positions("ur5", turned), dh_joint_positions("ur5", q), atol=1e-12)
    lo, hi = load_arm("panda").planning_limits()
    np.testing.assert_array_equal(lo, load_arm("panda").lower)


def test_bad_arm_inputs_name_the_field():
    with pytest.raises(ao.InputError) as err:
        load_arm("kuka")
    assert err.value.field == "arm" and err.value.value == "kuka"
    with pytest.raises(ao.InputError) as err:
        joint_positions("panda", np.zeros(6))
    assert err.value.field == "q"
    with pytest.raises(ao.InputError) as err:
        dh_joint_positions("ur5", [[0.0] * 5 + [float("nan")]])
    assert err.value.field == "q"
    good = ARMS["ur5"].__dict__
    for field, value in (("convention", "craig"), ("upper", [-7.0] * 6), ("link_radius", [0.1] * 5),
                         ("d", [0.0] * 5)):
        with pytest.raises(ao.InputError) as err:
            ArmSpec(**{**good, field: value})
        assert err.value.field == f"arm.{field}"


def test_arm2air_opt_and_the_planner_import_without_torch():
    code = ("import sys, arm2air_opt, arm2air_learn._motion, arm2air_learn._arm_scenes;"
            "print('torch' in sys.modules, 'pytorch_kinematics' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


@pytest.mark.parametrize("kind", SCENE_KINDS)
def test_scenes_are_seeded_valid_and_clear_of_the_base(kind):
    for seed in range(6):
        a = generate_arm_scene(kind, np.random.default_rng(seed))
        b = generate_arm_scene(kind, np.random.default_rng(seed))
        np.testing.assert_array_equal(a.lo, b.lo)
        np.testing.assert_array_equal(a.region_hi, b.region_hi)
        assert a.kind == kind and a.n_boxes >= 1 and len(a.region_names) >= 2
        assert np.all(a.hi >= a.lo) and np.all(a.region_hi > a.region_lo)
        # nearest point of each box footprint to the base axis
        near = np.clip(np.zeros(2), a.lo[:, :2], a.hi[:, :2])
        assert np.all(np.linalg.norm(near, axis=1) >= BASE_CLEARANCE_M - 1e-12)


def test_point_cloud_lies_on_box_surfaces_weighted_by_area():
    lo = np.array([[0.3, -0.5, 0.0], [0.5, 0.2, 0.0]])
    hi = np.array([[0.4, -0.4, 0.1], [0.9, 0.6, 0.4]])  # areas 0.06 and 0.96
    scene = ArmScene("custom", lo, hi, [[0.3, 0.0, 0.1]], [[0.4, 0.1, 0.2]], ("r",))
    pts = scene_point_cloud(scene, 20000, np.random.default_rng(0))
    assert pts.shape == (20000, 3)
    inside = np.all((pts[:, None] >= lo - 1e-12) & (pts[:, None] <= hi + 1e-12), axis=2)  # (n, 2)
    on_face = np.any(np.isclose(pts[:, None], lo) | np.isclose(pts[:, None], hi), axis=2)
    assert np.all(np.any(inside & on_face, axis=1))
    frac_small = np.mean(inside[:, 0])
    assert frac_small == pytest.approx(0.06 / 1.02, abs=0.01)
    with pytest.raises(ao.InputError) as err:
        scene_point_cloud(scene, 0, np.random.default_rng(0))
    assert err.value.field == "n"
    with pytest.raises(ao.InputError) as err:
        generate_arm_scene("kitchen", np.random.default_rng(0))
    assert err.value.field == "scene_kind"
