"""The relay scenario E = (g, t, B, Omega, N) of the paper, with its constraints and channel."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import _validate as v
from ._channel import ChannelModel
from ._errors import ScenarioError
from ._geometry import Building, ObstacleSet

__all__ = ["Workspace", "Provenance", "Scenario"]


@dataclass(frozen=True, eq=False)
class Workspace:
    """The operable box Omega = [min, max] and the relays' altitude corridor [z_min, z_max]."""

    min: np.ndarray
    max: np.ndarray
    z_min: float
    z_max: float

    def __post_init__(self) -> None:
        lo = v.vec3(self.min, "workspace.min")
        hi = v.vec3(self.max, "workspace.max")
        if np.any(hi <= lo):
            raise ScenarioError("workspace.max", hi.tolist(), f"must exceed min {lo.tolist()} on every axis")
        z_min = v.real(self.z_min, "altitude[0]")
        z_max = v.real(self.z_max, "altitude[1]")
        if z_min >= z_max:
            raise ScenarioError("altitude", [z_min, z_max], "needs z_min < z_max")
        if z_min < lo[2] or z_max > hi[2]:
            raise ScenarioError(
                "altitude", [z_min, z_max], f"must lie within the workspace heights [{lo[2]}, {hi[2]}]"
            )
        for name, value in (("min", lo), ("max", hi), ("z_min", z_min), ("z_max", z_max)):
            object.__setattr__(self, name, value)

    @property
    def size(self) -> np.ndarray:
        return self.max - self.min

    def contains(self, point, tol: float = 0.0) -> bool:
        p = np.asarray(point, dtype=float)
        return bool(np.all(p >= self.min - tol) and np.all(p <= self.max + tol))

    __eq__ = v.dataclass_eq
    __hash__ = object.__hash__


@dataclass(frozen=True)
class Provenance:
    """Where a scenario comes from, enough to rebuild it.

    Generated maps: ``family``, ``seed``, ``scale_h``, ``scale_v`` (and ``split``,
    ``attempt``: how many deterministic redraws the generator needed). Imported maps:
    ``family="cityjson"``, ``source`` (file name) and ``origin`` (the source-CRS point
    that became the local origin).
    """

    family: str = "custom"
    seed: int | None = None
    scale_h: float = 1.0
    scale_v: float = 1.0
    split: str | None = None
    attempt: int = 0
    source: str | None = None
    origin: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "family", v.text(self.family, "provenance.family"))
        if self.seed is not None:
            object.__setattr__(self, "seed", v.integer(self.seed, "provenance.seed", minimum=0))
        object.__setattr__(self, "scale_h", v.positive(self.scale_h, "provenance.scale_h"))
        object.__setattr__(self, "scale_v", v.positive(self.scale_v, "provenance.scale_v"))
        for name in ("split", "source"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, v.text(getattr(self, name), f"provenance.{name}"))
        object.__setattr__(self, "attempt", v.integer(self.attempt, "provenance.attempt", minimum=0))
        if self.origin is not None:
            origin = tuple(float(x) for x in v.vec3(self.origin, "provenance.origin"))
            object.__setattr__(self, "origin", origin)


@dataclass(frozen=True, eq=False)
class Scenario:
    """A gateway, a target, buildings, a workspace, N relays, and the hop constraints.

    ``r_max`` is the longest allowed hop and ``d_safe`` the least distance between any two
    nodes other than the gateway-target pair (metres). The minimum rate is
    ``channel.min_rate_bps``. ``dataclasses.replace(scn, relays=5)`` makes a validated copy.
    """

    gateway: np.ndarray
    target: np.ndarray
    buildings: tuple[Building, ...]
    workspace: Workspace
    relays: int
    r_max: float
    d_safe: float
    channel: ChannelModel
    provenance: Provenance = field(default_factory=Provenance)

    def __post_init__(self) -> None:
        g = v.vec3(self.gateway, "gateway")
        t = v.vec3(self.target, "target")
        buildings = tuple(self.buildings)
        for i, bld in enumerate(buildings):
            if not isinstance(bld, Building):
                raise ScenarioError(f"buildings[{i}]", bld, "must be a Building")
        for name, value in (("workspace", Workspace), ("channel", ChannelModel), ("provenance", Provenance)):
            if not isinstance(getattr(self, name), value):
                raise ScenarioError(name, getattr(self, name), f"must be a {value.__name__}")
        object.__setattr__(self, "gateway", g)
        object.__setattr__(self, "target", t)
        object.__setattr__(self, "buildings", buildings)
        object.__setattr__(self, "relays", v.integer(self.relays, "relays", minimum=1))
        object.__setattr__(self, "r_max", v.positive(self.r_max, "r_max"))
        object.__setattr__(self, "d_safe", v.non_negative(self.d_safe, "d_safe"))
        inside = self.obstacles.building_containing(np.stack([g, t]))
        for name, point, i in (("gateway", g, inside[0]), ("target", t, inside[1])):
            if not self.workspace.contains(point):
                raise ScenarioError(
                    name, point.tolist(),
                    f"lies outside the workspace [{self.workspace.min.tolist()}, {self.workspace.max.tolist()}]",
                )
            if i >= 0:
                label = f"building {i}" + (f" ({buildings[i].name})" if buildings[i].name else "")
                raise ScenarioError(name, point.tolist(), f"lies inside {label}")

    @property
    def n_hops(self) -> int:
        return self.relays + 1

    @cached_property
    def obstacles(self) -> ObstacleSet:
        """All building parts packed for the vectorised LoS test (built once, cached)."""
        return ObstacleSet.from_buildings(self.buildings)

    __eq__ = v.dataclass_eq
    __hash__ = object.__hash__
