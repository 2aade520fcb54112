"""Serial robot arms of the source domain, from their published Denavit-Hartenberg tables.

An :class:`ArmSpec` holds one DH table, the joint limits and the radius of a capsule around
each skeleton segment. The skeleton of a configuration is the ordered list of frame origins
from the base to the flange:

* ``"modified"`` (Craig) DH, row i = (a_{i-1}, alpha_{i-1}, d_i): frame i sits on joint i,
  so the skeleton is [o_0, o_1, ..., o_n, flange] (K = n + 2; o_0 is the base).
* ``"standard"`` DH, row i = (a_i, alpha_i, d_i): joint i turns about z_{i-1}, so the
  skeleton is [o_0, ..., o_{n-1}, o_n (+ flange_d along z_n)] (K = n + 1; o_0, the base, is
  joint 1's frame and the last point is the flange).

:func:`arm_urdf` writes the URDF text of an arm (one link per skeleton frame, a cylinder
around every segment); the shipped files under ``data/arms`` are exactly that text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arm2air_opt import InputError

__all__ = ["ArmSpec", "ARMS", "load_arm", "arm_names", "arm_urdf", "urdf_path", "write_urdfs"]

_CONVENTIONS = ("modified", "standard")
_DATA = Path(__file__).parent / "data" / "arms"


def _vector(value: object, field: str, n: int | None = None) -> np.ndarray:
    try:
        out = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(field, value, "must be a sequence of numbers") from None
    if out.ndim != 1 or (n is not None and out.shape[0] != n) or out.shape[0] == 0:
        raise InputError(field, value, f"must be a 1-D array of length {n if n is not None else '>= 1'}")
    if not np.all(np.isfinite(out)):
        raise InputError(field, value, "must be finite")
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class ArmSpec:
    """One serial arm: DH table (metres, radians), limits, and collision capsules.

    ``a``, ``d``, ``alpha`` are (n,) arrays in the order of ``convention`` (see the module
    docstring); ``lower``/``upper`` (n,) joint limits [rad], ``velocity`` (n,) [rad/s],
    ``effort`` (n,) [N m]; ``link_radius`` (K - 1,) the capsule radius [m] around skeleton
    segment k (p_k -> p_{k+1}); ``flange_d`` the flange offset along the last z axis [m].
    """

    name: str
    convention: str
    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    link_radius: np.ndarray
    flange_d: float = 0.0
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise InputError("arm.name", self.name, "must be an identifier-like string")
        if self.convention not in _CONVENTIONS:
            raise InputError("arm.convention", self.convention, f"must be one of {_CONVENTIONS}")
        a = _vector(self.a, "arm.a")
        n = a.shape[0]
        values = {"a": a}
        for name in ("d", "alpha", "lower", "upper", "velocity", "effort"):
            values[name] = _vector(getattr(self, name), f"arm.{name}", n)
        k = n + 2 if self.convention == "modified" else n + 1
        values["link_radius"] = _vector(self.link_radius, "arm.link_radius", k - 1)
        if np.any(values["upper"] <= values["lower"]):
            raise InputError("arm.upper", values["upper"].tolist(), "must exceed arm.lower on every joint")
        for name in ("velocity", "effort", "link_radius"):
            if np.any(values[name] <= 0.0):
                raise InputError(f"arm.{name}", values[name].tolist(), "must be > 0")
        if isinstance(self.flange_d, bool) or not isinstance(self.flange_d, (int, float)) \
                or not math.isfinite(self.flange_d):
            raise InputError("arm.flange_d", self.flange_d, "must be a finite number")
        for name, value in values.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "flange_d", float(self.flange_d))

    @property
    def dof(self) -> int:
        return int(self.a.shape[0])

    @property
    def n_nodes(self) -> int:
        """K, the number of skeleton points (base to flange)."""
        return self.dof + 2 if self.convention == "modified" else self.dof + 1

    @property
    def frame_names(self) -> tuple[str, ...]:
        """URDF link names whose origins are the skeleton points, base to flange."""
        first = 0 if self.convention == "modified" else 1
        return tuple(f"{self.name}_link{i}" for i in range(first, self.dof + 1)) + (f"{self.name}_flange",)

    def planning_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (n,) [rad] for sampling and planning: a revolute joint's pose repeats
        every turn, so a range wider than 2 pi (UR5: +-2 pi) is cut to [-pi, pi] without
        losing a single skeleton, and the planner does not search the same poses twice."""
        wide = self.upper - self.lower > 2 * math.pi
        return np.where(wide, -math.pi, self.lower), np.where(wide, math.pi, self.upper)

    def home(self) -> np.ndarray:
        """(n,) the middle of the planning ranges [rad]."""
        lo, hi = self.planning_limits()
        return 0.5 * (lo + hi)

    __hash__ = object.__hash__


_PI2 = math.pi / 2

# Franka Emika Panda: Craig (modified) DH and joint limits from Franka's robot documentation.
PANDA = ArmSpec(
    name="panda",
    convention="modified",
    a=[0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088],
    d=[0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0],
    alpha=[0.0, -_PI2, _PI2, _PI2, -_PI2, _PI2, _PI2],
    lower=[-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973],
    upper=[2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973],
    velocity=[2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61],
    effort=[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0],
    # segments: base column, shoulder (a point), upper arm, elbow offset, forearm,
    # wrist (a point), wrist offset, flange
    link_radius=[0.08, 0.07, 0.07, 0.065, 0.06, 0.06, 0.055, 0.05],
    flange_d=0.107,
    source="Franka Control Interface documentation: Denavit-Hartenberg parameters, limits",
)

# Universal Robots UR5 (CB3): standard DH from Universal Robots' published parameters.
UR5 = ArmSpec(
    name="ur5",
    convention="standard",
    a=[0.0, -0.425, -0.39225, 0.0, 0.0, 0.0],
    d=[0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823],
    alpha=[_PI2, 0.0, 0.0, _PI2, -_PI2, 0.0],
    lower=[-2 * math.pi] * 6,
    upper=[2 * math.pi] * 6,
    velocity=[3.15] * 6,
    effort=[150.0, 150.0, 150.0, 28.0, 28.0, 28.0],
    # segments: base column, upper arm, forearm, wrist 1, wrist 2, wrist 3 (to the flange)
    link_radius=[0.075, 0.06, 0.05, 0.045, 0.045, 0.04],
    source="Universal Robots: DH parameters for calculations of kinematics and dynamics (UR5)",
)

ARMS: dict[str, ArmSpec] = {"panda": PANDA, "ur5": UR5}


def arm_names() -> tuple[str, ...]:
    return tuple(ARMS)


def load_arm(name: object) -> ArmSpec:
    """The shipped arm called ``name`` ("panda" or "ur5"); an ArmSpec passes through."""
    if isinstance(name, ArmSpec):
        return name
    if not isinstance(name, str) or name not in ARMS:
        raise InputError("arm", name, f"unknown arm; known arms are {sorted(ARMS)}")
    return ARMS[name]


def urdf_path(name: str) -> Path:
    """Path of the shipped URDF file of arm ``name``."""
    return _DATA / f"{load_arm(name).name}.urdf"


# ---------------------------------------------------------------------------- URDF text


def _num(x: float) -> str:
    """Shortest round-trip text of a float, with -0.0 and 1e-17 noise written as 0."""
    x = float(x)
    return "0" if abs(x) < 1e-15 else repr(x)


def _triple(v) -> str:
    return " ".join(_num(x) for x in v)


def _child_origins(arm: ArmSpec) -> list[tuple[np.ndarray, np.ndarray]]:
    """(xyz, rpy) of each joint's origin in its parent link, joints 1..n then the flange.

    Both conventions reduce to a fixed transform followed by a rotation about z:
    modified row i gives TransX(a_{i-1}) RotX(alpha_{i-1}) TransZ(d_i); standard row i-1
    gives TransZ(d_{i-1}) TransX(a_{i-1}) RotX(alpha_{i-1}) (identity for joint 1).
    """
    out = []
    n = arm.dof
    if arm.convention == "modified":
        for i in range(n):
            a, al, d = arm.a[i], arm.alpha[i], arm.d[i]
            out.append((np.array([a, -math.sin(al) * d, math.cos(al) * d]), np.array([al, 0.0, 0.0])))
        out.append((np.array([0.0, 0.0, arm.flange_d]), np.zeros(3)))
    else:
        out.append((np.zeros(3), np.zeros(3)))
        for i in range(n):
            a, al, d = arm.a[i], arm.alpha[i], arm.d[i]
            fd = arm.flange_d if i == n - 1 else 0.0
            out.append((np.array([a, -math.sin(al) * fd, d + math.cos(al) * fd]), np.array([al, 0.0, 0.0])))
    return out


def _cylinder(xyz: np.ndarray, radius: float) -> str:
    """A collision element around the segment from the link origin to ``xyz``."""
    length = float(np.linalg.norm(xyz))
    if length < 1e-12:
        return f'    <collision>\n      <geometry><sphere radius="{_num(radius)}"/></geometry>\n    </collision>\n'
    u = xyz / length
    pitch = math.acos(max(-1.0, min(1.0, u[2])))  # Rz(yaw) Ry(pitch) maps z onto u
    yaw = math.atan2(u[1], u[0]) if abs(u[2]) < 1.0 - 1e-15 else 0.0
    return (
        "    <collision>\n"
        f'      <origin xyz="{_triple(xyz / 2)}" rpy="0 {_num(pitch)} {_num(yaw)}"/>\n'
        f'      <geometry><cylinder radius="{_num(radius)}" length="{_num(length)}"/></geometry>\n'
        "    </collision>\n"
    )


def arm_urdf(arm: ArmSpec | str) -> str:
    """URDF text of ``arm``: links ``<name>_link0..n`` and ``<name>_flange``, revolute joints
    ``<name>_joint1..n`` about z with the datasheet limits, and a cylinder (a sphere where
    the segment has no length) around each skeleton segment."""
    arm = load_arm(arm)
    origins = _child_origins(arm)
    links = [f"{arm.name}_link{i}" for i in range(arm.dof + 1)] + [f"{arm.name}_flange"]
    # the link that carries skeleton segment k is the link whose origin is point k
    first = 0 if arm.convention == "modified" else 1
    radius = {first + k: float(r) for k, r in enumerate(arm.link_radius)}
    text = ['<?xml version="1.0"?>\n', f'<robot name="{arm.name}">\n',
            f"  <!-- {arm.convention} DH; {arm.source}. Generated by arm2air_learn.arm_urdf. -->\n"]
    for i, link in enumerate(links):
        body = _cylinder(origins[i][0], radius[i]) if i in radius and i < len(origins) else ""
        text.append(f'  <link name="{link}">\n{body}  </link>\n' if body else f'  <link name="{link}"/>\n')
    for i in range(arm.dof):
        xyz, rpy = origins[i]
        text.append(
            f'  <joint name="{arm.name}_joint{i + 1}" type="revolute">\n'
            f'    <parent link="{links[i]}"/>\n    <child link="{links[i + 1]}"/>\n'
            f'    <origin xyz="{_triple(xyz)}" rpy="{_triple(rpy)}"/>\n    <axis xyz="0 0 1"/>\n'
            f'    <limit lower="{_num(arm.lower[i])}" upper="{_num(arm.upper[i])}" '
            f'effort="{_num(arm.effort[i])}" velocity="{_num(arm.velocity[i])}"/>\n'
            "  </joint>\n"
        )
    xyz, rpy = origins[arm.dof]
    text.append(
        f'  <joint name="{arm.name}_flange_joint" type="fixed">\n'
        f'    <parent link="{links[arm.dof]}"/>\n    <child link="{links[-1]}"/>\n'
        f'    <origin xyz="{_triple(xyz)}" rpy="{_triple(rpy)}"/>\n'
        "  </joint>\n"
    )
    text.append("</robot>\n")
    return "".join(text)


def write_urdfs(directory: str | Path = _DATA) -> list[Path]:
    """Write ``<name>.urdf`` for every arm in :data:`ARMS`; returns the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in ARMS:
        path = directory / f"{name}.urdf"
        path.write_text(arm_urdf(name), encoding="utf-8")
        paths.append(path)
    return paths
