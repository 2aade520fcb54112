"""The relay scenario E = (g, t, B, Omega, N) of the paper, with its constraints and channel."""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .. import _validate as v
from .._errors import ScenarioError
from ._channel import ChannelModel
from ._geometry import LOS_TOL_M, Box, Building, ConvexPolytope, ObstacleSet

__all__ = ["Workspace", "Provenance", "Scenario", "RangeWarning", "MAX_RELAYS", "MAX_BUILDINGS", "MAX_LENGTH_M",
           "MIN_SPAN_M", "CLEARANCE_PER_RANGE"]

# What a scenario may ask for. Far beyond real use (hundreds of relays at most, cities of
# 60,000 buildings, maps of a few km), and low enough that a typo cannot make numpy allocate
# terabytes (the verifier holds (N+2)^2 node pairs) or overflow float64 in squared lengths.
MAX_RELAYS = 1_000
MAX_BUILDINGS = 250_000
MAX_LENGTH_M = 1e8  # every coordinate (in absolute value), r_max and d_safe
MIN_SPAN_M = 1e-6   # the least gateway-target distance: the verifier's length tolerance

# The default line-of-sight clearance, as a fraction of r_max: 0.25 m at the paper's 13.5 m
# range, so it scales with the map (0.083 m on a 1x map, where r_max is 4.5 m).
CLEARANCE_PER_RANGE = 0.25 / 13.5

# A channel whose minimum-rate range falls short of r_max by more than this (relative) is
# reported: rounding in ChannelModel.paper(r_max) stays far below it.
_RANGE_RTOL = 1e-9


class RangeWarning(UserWarning):
    """The channel cannot carry the minimum rate over the full ``r_max``: every hop longer
    than the channel's range fails the rate constraint, so r_max does not bind."""


@dataclass(frozen=True, eq=False)
class Workspace:
    """The operable box Omega = [min, max] and the relays' altitude corridor [z_min, z_max]."""

    min: np.ndarray
    max: np.ndarray
    z_min: float
    z_max: float

    def __post_init__(self) -> None:
        lo = v.vec3(self.min, "workspace.min", bound=MAX_LENGTH_M)
        hi = v.vec3(self.max, "workspace.max", bound=MAX_LENGTH_M)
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
    ``channel.min_rate_bps``. ``clearance_m`` is the line-of-sight clearance: a hop keeps line
    of sight when it stays outside every building grown by it (each face moved out by
    ``clearance_m``), the margin real radio links need (a first-Fresnel-zone margin, see
    ``fresnel_radius_m``). It defaults to ``CLEARANCE_PER_RANGE * r_max`` (0.25 m at r_max
    13.5 m), so it scales with the map; the verifier enforces it and the free-space corridors
    use it, so every method is judged, and the corridor model certified, on one geometry.
    ``dataclasses.replace(scn, relays=5)`` makes a validated copy (with the same clearance).

    ``buildings`` holds :class:`Building` objects; a bare ``Box`` or ``ConvexPolytope`` is
    taken as a one-part building (``Building.box(lo, hi, name)`` makes a named one).
    ``channel`` defaults to ``ChannelModel.paper(r_max)``, whose minimum rate falls exactly at
    ``r_max``.

    Endpoints must keep the clearance: a gateway or target inside a building, or closer to one
    than ``clearance_m`` (inside the building grown by it), is refused with a
    :class:`ScenarioError` naming the endpoint, the building and the clearance, because every
    hop that leaves such a point is blocked and no chain can be feasible.

    Bounds: at most ``MAX_RELAYS`` relays and ``MAX_BUILDINGS`` buildings; coordinates,
    ``r_max`` and ``d_safe`` within ``MAX_LENGTH_M``. A channel whose minimum rate does not
    reach ``r_max`` (``channel.range_for_rate_m(min_rate_bps) < r_max``) is accepted with a
    :class:`RangeWarning`: the rate, not r_max, then limits the hops.
    """

    gateway: np.ndarray
    target: np.ndarray
    buildings: tuple[Building, ...]
    workspace: Workspace
    relays: int
    r_max: float
    d_safe: float
    channel: ChannelModel | None = None
    provenance: Provenance = field(default_factory=Provenance)
    clearance_m: float | None = None

    def __post_init__(self) -> None:
        g = v.vec3(self.gateway, "gateway")
        t = v.vec3(self.target, "target")
        if isinstance(self.buildings, (str, bytes, dict)) or not isinstance(self.buildings, Iterable):
            raise ScenarioError("buildings", self.buildings, "must be a sequence of Building (may be empty)")
        buildings = tuple(self.buildings)
        if len(buildings) > MAX_BUILDINGS:
            raise ScenarioError("buildings", f"{len(buildings):,} buildings", f"at most {MAX_BUILDINGS:,} are allowed")
        # A bare convex part is a one-part building: what a hand-built scenario usually means.
        buildings = tuple(Building((b,)) if isinstance(b, (Box, ConvexPolytope)) else b for b in buildings)
        for i, bld in enumerate(buildings):
            if not isinstance(bld, Building):
                raise ScenarioError(f"buildings[{i}]", bld, "must be a Building, a Box or a ConvexPolytope")
        object.__setattr__(self, "r_max", v.positive(self.r_max, "r_max", maximum=MAX_LENGTH_M))
        if self.channel is None:
            object.__setattr__(self, "channel", ChannelModel.paper(self.r_max))
        for name, value in (("workspace", Workspace), ("channel", ChannelModel), ("provenance", Provenance)):
            if not isinstance(getattr(self, name), value):
                raise ScenarioError(name, getattr(self, name), f"must be a {value.__name__}")
        object.__setattr__(self, "gateway", g)
        object.__setattr__(self, "target", t)
        object.__setattr__(self, "buildings", buildings)
        object.__setattr__(self, "relays", v.integer(self.relays, "relays", minimum=1, maximum=MAX_RELAYS))
        object.__setattr__(self, "d_safe", v.non_negative(self.d_safe, "d_safe", maximum=MAX_LENGTH_M))
        clearance = CLEARANCE_PER_RANGE * self.r_max if self.clearance_m is None else self.clearance_m
        object.__setattr__(self, "clearance_m", v.non_negative(clearance, "clearance_m", maximum=0.5 * self.r_max))
        self._check_building_extent()
        inside = self.obstacles.building_containing(np.stack([g, t]))
        for name, point, i in (("gateway", g, inside[0]), ("target", t, inside[1])):
            if not self.workspace.contains(point):
                raise ScenarioError(
                    name, point.tolist(),
                    f"lies outside the workspace [{self.workspace.min.tolist()}, {self.workspace.max.tolist()}]",
                )
            if i >= 0:
                raise ScenarioError(name, point.tolist(), f"lies inside {self._label(i)}")
        if np.linalg.norm(t - g) <= MIN_SPAN_M:     # both inside the workspace: no overflow here
            raise ScenarioError("target", t.tolist(), f"coincides with the gateway {g.tolist()}: a chain needs two "
                                                      f"endpoints at least {MIN_SPAN_M:g} m apart")
        self._check_endpoint_clearance()
        self._check_channel_range()

    def _label(self, i: int) -> str:
        return f"building {i}" + (f" ({self.buildings[i].name})" if self.buildings[i].name else "")

    def _check_endpoint_clearance(self) -> None:
        """Refuse an endpoint inside a building grown by the clearance: the verifier blocks
        every hop that passes through that region over positive length, so every hop from
        the endpoint would be blocked."""
        if self.clearance_m <= LOS_TOL_M:
            return  # the same as the inside test above
        obs = self.obstacles
        near = obs.building_containing(np.stack([self.gateway, self.target]), grow=self.clearance_m - LOS_TOL_M)
        for name, point, i in (("gateway", self.gateway, near[0]), ("target", self.target, near[1])):
            if i < 0:
                continue
            parts = obs.building_of_part == i
            gap = float(np.min(np.max(obs.a[parts] @ point - obs.b[parts], axis=1)))  # beyond the nearest face
            raise ScenarioError(
                name, point.tolist(),
                f"lies {max(gap, 0.0):.3g} m from {self._label(int(i))}, inside its line-of-sight clearance "
                f"of {self.clearance_m:g} m (clearance_m): every hop from it would be blocked; move it "
                f"at least {self.clearance_m:g} m from the building",
            )

    def _check_building_extent(self) -> None:
        obs = self.obstacles
        if not len(obs.aabb_min):
            return
        far = np.maximum(np.abs(obs.aabb_min), np.abs(obs.aabb_max)).max(axis=1)
        k = int(np.argmax(far))
        if far[k] > MAX_LENGTH_M:
            i = int(obs.building_of_part[k])
            raise ScenarioError(f"buildings[{i}]", f"extent {far[k]:g} m",
                                f"coordinates must lie within +-{MAX_LENGTH_M:g} m")

    def _check_channel_range(self) -> None:
        ch = self.channel
        if ch.min_rate_bps <= 0.0:
            return
        reach = ch.range_for_rate_m(ch.min_rate_bps)
        if reach < self.r_max * (1.0 - _RANGE_RTOL):
            warnings.warn(
                f"r_max = {self.r_max:g} m exceeds the channel's range {reach:.6g} m at min_rate_bps = "
                f"{ch.min_rate_bps:g}: every hop longer than {reach:.6g} m fails the rate constraint "
                f"(ChannelModel.paper(r_max) matches the two)",
                RangeWarning, stacklevel=4,  # the caller of Scenario(...)
            )
    @property
    def n_hops(self) -> int:
        return self.relays + 1

    @cached_property
    def obstacles(self) -> ObstacleSet:
        """All building parts packed for the vectorised LoS test (built once, cached)."""
        return ObstacleSet.from_buildings(self.buildings)

    __eq__ = v.dataclass_eq
    __hash__ = object.__hash__
