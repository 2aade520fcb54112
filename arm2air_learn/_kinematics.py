"""Forward kinematics of the source arms: skeleton points from joint configurations.

:func:`joint_positions` is the reference: pytorch-kinematics on the shipped URDF, in float64.
:func:`dh_joint_positions` is the same map written directly from the DH table in numpy; the
planner calls it millions of times on small batches, where torch's per-call cost dominates.
torch is imported only when :func:`joint_positions` is first called.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from arm2air_opt import InputError

from ._arms import ArmSpec, arm_urdf, load_arm

__all__ = ["joint_positions", "dh_joint_positions", "check_configurations"]


def check_configurations(arm: ArmSpec, q: object, field: str = "q") -> np.ndarray:
    """q as a finite float64 array of shape (n,) or (B, n), n = arm.dof."""
    try:
        out = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, q, f"must be numbers of shape (B, {arm.dof})") from None
    if out.ndim not in (1, 2) or out.shape[-1] != arm.dof:
        raise InputError(field, getattr(out, "shape", q), f"must have shape (B, {arm.dof}) or ({arm.dof},)")
    if not np.all(np.isfinite(out)):
        raise InputError(field, q, "must be finite")
    return out


@lru_cache(maxsize=None)
def _fixed_transforms(arm: ArmSpec) -> np.ndarray:
    """(n + 1, 4, 4) constant factors C_i of the DH product, with the joint rotation Rz(q_i)
    on the right of C_i (modified) or on its left (standard); the last entry is the flange."""
    def rot_x(al):
        c, s = np.cos(al), np.sin(al)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def trans(x=0.0, z=0.0):
        m = np.eye(4)
        m[0, 3], m[2, 3] = x, z
        return m

    n = arm.dof
    out = np.empty((n + 1, 4, 4))
    for i in range(n):
        a, al, d = arm.a[i], arm.alpha[i], arm.d[i]
        if arm.convention == "modified":  # T_i = RotX(al) TransX(a) [RotZ(q)] TransZ(d)
            out[i] = rot_x(al) @ trans(x=a) @ trans(z=d)
        else:  # T_i = [RotZ(q)] TransZ(d) TransX(a) RotX(al)
            out[i] = trans(z=d) @ trans(x=a) @ rot_x(al)
    out[n] = trans(z=arm.flange_d)
    return out


def _rot_z_right(m: np.ndarray, q: np.ndarray) -> np.ndarray:
    """m @ RotZ(q) for (B, 4, 4) m and (B,) q: only the first two columns change."""
    c, s = np.cos(q)[:, None], np.sin(q)[:, None]
    out = m.copy()
    out[:, :, 0] = c * m[:, :, 0] + s * m[:, :, 1]
    out[:, :, 1] = -s * m[:, :, 0] + c * m[:, :, 1]
    return out


def dh_joint_positions(arm: ArmSpec | str, q: object) -> np.ndarray:
    """(B, K, 3) skeleton points [m], base to flange, for configurations q (B, n) [rad].

    A single configuration (n,) gives (K, 3). Same map as :func:`joint_positions`.
    """
    arm = load_arm(arm)
    q = check_configurations(arm, q)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    fixed = _fixed_transforms(arm)
    t = np.broadcast_to(np.eye(4), (q.shape[0], 4, 4)).copy()
    points = [t[:, :3, 3].copy()]
    for i in range(arm.dof):
        if arm.convention == "modified":
            t = _rot_z_right(t @ fixed[i], q[:, i])
        else:
            t = _rot_z_right(t, q[:, i]) @ fixed[i]
        if arm.convention == "modified" or i < arm.dof - 1:
            points.append(t[:, :3, 3].copy())
    t = t @ fixed[arm.dof]
    points.append(t[:, :3, 3].copy())
    out = np.stack(points, axis=1)
    return out[0] if single else out


def _origin_matrix(origin) -> np.ndarray:
    """(4, 4) float64 transform of a URDF <origin> (xyz, fixed-axis roll-pitch-yaw)."""
    out = np.eye(4)
    if origin is None:
        return out
    r, p, y = (float(x) for x in (origin.rpy or (0.0, 0.0, 0.0)))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    out[:3, :3] = np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                            [-sp, cp * sr, cp * cr]])
    out[:3, 3] = [float(x) for x in (origin.xyz or (0.0, 0.0, 0.0))]
    return out


@lru_cache(maxsize=None)
def _chain(name: str):
    import pytorch_kinematics as pk
    import torch
    from pytorch_kinematics.transforms import Transform3d
    from pytorch_kinematics.urdf_parser_py.urdf import URDF

    text = arm_urdf(name)
    built = pk.build_chain_from_urdf(text.encode("utf-8"))
    # pytorch-kinematics parses joint origins in float32 (errors near 1e-8 m), and
    # .to(float64) cannot bring the lost digits back: put exact float64 offsets on the
    # frames and build the float64 chain from them.
    origins = {j.name: j.origin for j in URDF.from_xml_string(text.encode("utf-8")).joints}
    stack = [built._root]
    while stack:
        frame = stack.pop()
        if frame.joint.name in origins:
            m = torch.as_tensor(_origin_matrix(origins[frame.joint.name]), dtype=torch.float64)
            frame.joint.offset = Transform3d(matrix=m.unsqueeze(0), dtype=torch.float64)
        stack.extend(frame.children)
    chain = pk.Chain(built._root.to(device="cpu", dtype=torch.float64), dtype=torch.float64)
    arm = load_arm(name)
    joints = chain.get_joint_parameter_names()
    expected = [f"{name}_joint{i + 1}" for i in range(arm.dof)]
    if list(joints) != expected:  # the URDF is ours; a different order would be a bug
        raise RuntimeError(f"joint order {joints} differs from {expected}")
    return chain, chain.get_frame_indices(*arm.frame_names)


def joint_positions(arm: ArmSpec | str, q: object) -> np.ndarray:
    """(B, K, 3) float64 skeleton points [m]: the origins of the arm's skeleton frames
    (:attr:`ArmSpec.frame_names`), base to flange, by pytorch-kinematics on the arm's URDF.

    ``q`` (B, n) joint angles [rad] (a single (n,) configuration gives (K, 3)).
    """
    import torch

    arm = load_arm(arm)
    if arm is not load_arm(arm.name):
        raise InputError("arm", arm.name, "joint_positions needs a shipped arm (see ARMS)")
    q = check_configurations(arm, q)
    single = q.ndim == 1
    chain, frames = _chain(arm.name)
    with torch.no_grad():
        th = torch.tensor(np.atleast_2d(q), dtype=torch.float64)
        mats = chain.forward_kinematics(th, frame_indices=frames)
        out = np.stack([mats[name].get_matrix()[:, :3, 3].numpy() for name in arm.frame_names], axis=1)
    return out[0] if single else out
