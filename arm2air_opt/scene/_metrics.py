"""The exact verifier: every metric of "Backbone Feasibility and Metrics" plus one flag per
hard constraint, vectorised over chains, hops, relay pairs and obstacles.

Tolerances (absolute unless noted), the same for every method that is judged:
``LENGTH_TOL_M`` for range, altitude, workspace and separation; ``RATE_RTOL`` (relative)
for the minimum rate. LoS: a hop is blocked when it passes through a building grown by the
scenario's ``clearance_m`` (every face moved out) and shrunk by ``LOS_TOL_M``, so grazing the
clearance boundary keeps line of sight (see ``_geometry``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .._errors import ChainError
from .._validate import dataclass_eq, numeric_leaves
from ._geometry import LOS_TOL_M, segments_blocked
from ._scenario import MAX_LENGTH_M, Scenario

__all__ = ["Metrics", "MetricsBatch", "evaluate", "evaluate_many", "blocked_hops", "as_chain", "straight_chain",
           "straight_line_bound", "LENGTH_TOL_M", "RATE_RTOL"]

LENGTH_TOL_M = 1e-6
RATE_RTOL = 1e-6


def as_chain(scenario: Scenario, points) -> np.ndarray:
    """A full chain, shape (N+2, 3), from N+2 points or from the N relays alone
    (the scenario's gateway and target are then added at the ends). Every entry must be a
    number: strings and booleans are refused, as they are in scenario files."""
    numeric_leaves(points, "chain", ChainError)
    try:
        pts = _finite_points(points, "chain")
    except OverflowError:  # an integer beyond float range
        raise ChainError("chain", points, "must be finite") from None
    if pts.size and float(np.max(np.abs(pts))) > MAX_LENGTH_M:  # squared lengths would overflow
        raise ChainError("chain", pts.tolist(), f"coordinates must lie within +-{MAX_LENGTH_M:g} m")
    n = scenario.relays
    if pts.shape == (n, 3):
        pts = np.vstack([scenario.gateway, pts, scenario.target])
    if pts.shape != (n + 2, 3):
        raise ChainError("chain", pts.shape, f"must have shape ({n + 2}, 3) or ({n}, 3) for N={n}")
    return pts


def straight_line_bound(scenario: Scenario) -> float:
    """|t - g| / (N+1) metres: no chain's longest hop is shorter (valid for every chain, and
    tight only when the straight line is nearly free)."""
    return float(np.linalg.norm(scenario.target - scenario.gateway)) / scenario.n_hops


def straight_chain(scenario: Scenario) -> np.ndarray:
    """Relays evenly spaced on the gateway-target segment, shape (N+2, 3)."""
    s = np.linspace(0.0, 1.0, scenario.relays + 2)[:, None]
    return (1.0 - s) * scenario.gateway + s * scenario.target


@dataclass(frozen=True, eq=False)
class MetricsBatch:
    """Metrics of K chains; every array has the chains on axis 0.

    Shapes: ``hop_*`` (K, N+1); ``relay_*`` (K, N); ``pair_too_close`` (K, N+2, N+2)
    (symmetric; the gateway-target pair is exempt); totals (K,). ``blocked_pairs`` lists
    (chain, hop, building) for every blocking building. ``move_m`` is NaN without a prior.
    """

    chains: np.ndarray
    hop_dist_m: np.ndarray
    hop_los: np.ndarray
    hop_in_range: np.ndarray
    hop_capacity_bps: np.ndarray
    hop_rate_ok: np.ndarray
    relay_altitude_ok: np.ndarray
    relay_in_workspace: np.ndarray
    pair_too_close: np.ndarray
    min_separation_m: np.ndarray
    endpoints_ok: np.ndarray
    blocked_pairs: np.ndarray
    feasible: np.ndarray
    c_bot_bps: np.ndarray
    c_eff_bps: np.ndarray
    delay_s: np.ndarray
    move_m: np.ndarray
    capacity_var_bps2: np.ndarray
    d_max_m: np.ndarray
    hop_dist_var_m2: np.ndarray
    length_m: np.ndarray

    def __len__(self) -> int:
        return len(self.chains)

    def __getitem__(self, k: int) -> "Metrics":
        rows = self.blocked_pairs[self.blocked_pairs[:, 0] == k]
        blockers = tuple(tuple(rows[rows[:, 1] == h, 2].tolist()) for h in range(self.hop_dist_m.shape[1]))
        too_close_i, too_close_j = np.nonzero(np.triu(self.pair_too_close[k], 1))
        move = float(self.move_m[k])
        return Metrics(
            chain=self.chains[k].copy(),
            hop_dist_m=self.hop_dist_m[k].copy(),
            hop_los=self.hop_los[k].copy(),
            hop_in_range=self.hop_in_range[k].copy(),
            hop_capacity_bps=self.hop_capacity_bps[k].copy(),
            hop_rate_ok=self.hop_rate_ok[k].copy(),
            hop_blockers=blockers,
            relay_altitude_ok=self.relay_altitude_ok[k].copy(),
            relay_in_workspace=self.relay_in_workspace[k].copy(),
            separation_violations=tuple(zip(too_close_i.tolist(), too_close_j.tolist())),
            min_separation_m=float(self.min_separation_m[k]),
            endpoints_ok=bool(self.endpoints_ok[k]),
            feasible=bool(self.feasible[k]),
            c_bot_bps=float(self.c_bot_bps[k]),
            c_eff_bps=float(self.c_eff_bps[k]),
            delay_s=float(self.delay_s[k]),
            move_m=None if np.isnan(move) else move,
            capacity_var_bps2=float(self.capacity_var_bps2[k]),
            d_max_m=float(self.d_max_m[k]),
            hop_dist_var_m2=float(self.hop_dist_var_m2[k]),
            length_m=float(self.length_m[k]),
        )


@dataclass(frozen=True, eq=False)
class Metrics:
    """Metrics and hard-constraint flags of one chain (N relays, N+1 hops).

    Per hop (N+1,): ``hop_dist_m``, ``hop_los``, ``hop_in_range``, ``hop_capacity_bps``,
    ``hop_rate_ok``, and ``hop_blockers`` (indices of the buildings blocking each hop).
    Per relay (N,): ``relay_altitude_ok``, ``relay_in_workspace``.
    ``separation_violations``: node index pairs closer than ``d_safe`` (0 = gateway,
    N+1 = target). Totals in SI units; ``move_m`` is None when no prior was given.
    """

    chain: np.ndarray
    hop_dist_m: np.ndarray
    hop_los: np.ndarray
    hop_in_range: np.ndarray
    hop_capacity_bps: np.ndarray
    hop_rate_ok: np.ndarray
    hop_blockers: tuple[tuple[int, ...], ...]
    relay_altitude_ok: np.ndarray
    relay_in_workspace: np.ndarray
    separation_violations: tuple[tuple[int, int], ...]
    min_separation_m: float
    endpoints_ok: bool
    feasible: bool
    c_bot_bps: float
    c_eff_bps: float
    delay_s: float
    move_m: float | None
    capacity_var_bps2: float
    d_max_m: float
    hop_dist_var_m2: float
    length_m: float

    @property
    def constraints(self) -> dict[str, bool]:
        """One flag per hard constraint; the chain is feasible when all hold."""
        return {
            "los": bool(self.hop_los.all()),
            "range": bool(self.hop_in_range.all()),
            "rate": bool(self.hop_rate_ok.all()),
            "separation": not self.separation_violations,
            "altitude": bool(self.relay_altitude_ok.all()),
            "workspace": bool(self.relay_in_workspace.all()),
            "endpoints": self.endpoints_ok,
        }

    def violations(self, scenario: Scenario) -> list[str]:
        """Readable reasons, one per violated constraint instance; empty when feasible."""
        n = len(self.chain) - 2
        name = _node_namer(n)
        out = []
        if not self.endpoints_ok:
            out.append("chain: its first and last points are not the gateway and the target")
        for h in range(n + 1):
            hop = f"hop {h} ({name(h)} -> {name(h + 1)})"
            if not self.hop_los[h]:
                labels = ", ".join(_building_label(scenario, b) for b in self.hop_blockers[h])
                out.append(f"{hop}: no line of sight, blocked by {labels}")
            if not self.hop_in_range[h]:
                dist, r_max = _apart(self.hop_dist_m[h], scenario.r_max)
                out.append(f"{hop}: {dist} m exceeds r_max {r_max} m")
            if self.hop_los[h] and not self.hop_rate_ok[h]:
                cap, c_min = _apart(self.hop_capacity_bps[h] / 1e6, scenario.channel.min_rate_bps / 1e6)
                out.append(f"{hop}: capacity {cap} Mbit/s is below the minimum {c_min} Mbit/s")
        ws = scenario.workspace
        for r in range(n):
            z = self.chain[r + 1, 2]
            if not self.relay_altitude_ok[r]:
                out.append(f"{name(r + 1)}: altitude {z:.3f} m outside [{ws.z_min:g}, {ws.z_max:g}] m")
            if not self.relay_in_workspace[r]:
                out.append(f"{name(r + 1)}: {np.round(self.chain[r + 1], 3).tolist()} is outside the workspace")
        for i, j in self.separation_violations:
            dist, d_safe = _apart(float(np.linalg.norm(self.chain[i] - self.chain[j])), scenario.d_safe)
            out.append(f"{name(i)} and {name(j)}: {dist} m apart, closer than d_safe {d_safe} m")
        return out

    def to_dict(self) -> dict:
        """JSON-ready: arrays as lists, flags as booleans, SI units."""
        out = {}
        for f in fields(self):
            val = getattr(self, f.name)
            if isinstance(val, np.ndarray):
                val = val.tolist()
            elif isinstance(val, tuple):
                val = [list(x) for x in val]
            out[f.name] = val
        out["constraints"] = self.constraints
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "Metrics":
        missing = [f.name for f in fields(cls) if not isinstance(data, dict) or f.name not in data]
        if missing:
            raise ChainError(f"metrics.{missing[0]}", None, "is missing")
        kwargs = {}
        for f in fields(cls):
            val = data[f.name]
            if f.name in ("hop_blockers", "separation_violations"):
                val = tuple(tuple(int(x) for x in item) for item in val)
            elif isinstance(val, list):
                dtype = bool if f.name in _BOOL_ARRAYS else float
                val = np.array(val, dtype=dtype).reshape(-1, 3) if f.name == "chain" else np.array(val, dtype=dtype)
            kwargs[f.name] = val
        return cls(**kwargs)

    __eq__ = dataclass_eq
    __hash__ = object.__hash__


_BOOL_ARRAYS = {"hop_los", "hop_in_range", "hop_rate_ok", "relay_altitude_ok", "relay_in_workspace"}


def evaluate(scenario: Scenario, chain, prior=None) -> Metrics:
    """Verify one chain exactly; ``chain`` and ``prior`` as for :func:`as_chain`."""
    full = as_chain(scenario, chain)[None]
    priors = None if prior is None else as_chain(scenario, prior)[None]
    return evaluate_many(scenario, full, priors)[0]


def blocked_hops(scenario: Scenario, chains) -> tuple[np.ndarray, np.ndarray]:
    """The hops of chains ((K, M, 3), M >= 2 points each) that a building blocks, at the
    scenario's clearance, as the verifier judges line of sight: (hop, part) of every blocked
    pair, hop h of chain k numbered k (M - 1) + h (``segments_blocked``)."""
    x = _finite_points(chains, "chains")
    if x.ndim != 3 or x.shape[1] < 2:
        raise ChainError("chains", x.shape, "must have shape (K, M >= 2, 3)")
    return segments_blocked(x[:, :-1].reshape(-1, 3), x[:, 1:].reshape(-1, 3), scenario.obstacles,
                            LOS_TOL_M - scenario.clearance_m)


def evaluate_many(scenario: Scenario, chains, priors=None) -> MetricsBatch:
    """Verify K chains at once.

    Args:
        chains: (K, N+2, 3) metres.
        priors: None, one prior chain (N+2, 3), or one per chain (K, N+2, 3); Move is the
            mean relay displacement from it.
    """
    n = scenario.relays
    x = _finite_points(chains, "chains")
    if x.ndim != 3 or x.shape[1:] != (n + 2, 3):
        raise ChainError("chains", x.shape, f"must have shape (K, {n + 2}, 3) for N={n}")
    k = len(x)
    ch = scenario.channel
    ws = scenario.workspace

    starts, ends = x[:, :-1], x[:, 1:]
    hop_dist = np.linalg.norm(ends - starts, axis=2)
    seg, bld = blocked_hops(scenario, x)
    hop_los = np.ones(k * (n + 1), dtype=bool)
    hop_los[seg] = False
    hop_los = hop_los.reshape(k, n + 1)
    blocked_pairs = np.stack([seg // (n + 1), seg % (n + 1), bld], axis=1).astype(np.int64)

    capacity = ch.capacity_bps(hop_dist, hop_los)
    hop_in_range = hop_dist <= scenario.r_max + LENGTH_TOL_M
    hop_rate_ok = capacity >= ch.min_rate_bps * (1.0 - RATE_RTOL)

    relays = x[:, 1:-1]
    z = relays[..., 2]
    relay_altitude_ok = (z >= ws.z_min - LENGTH_TOL_M) & (z <= ws.z_max + LENGTH_TOL_M)
    relay_in_workspace = np.all(
        (relays >= ws.min - LENGTH_TOL_M) & (relays <= ws.max + LENGTH_TOL_M), axis=2
    )

    pair_dist = np.linalg.norm(x[:, :, None, :] - x[:, None, :, :], axis=3)
    exempt = np.eye(n + 2, dtype=bool)
    exempt[0, -1] = exempt[-1, 0] = True  # gateway and target are given, not placed
    pair_too_close = (pair_dist < scenario.d_safe - LENGTH_TOL_M) & ~exempt
    min_sep = np.min(np.where(exempt, np.inf, pair_dist).reshape(k, -1), axis=1)

    endpoints_ok = np.all(
        np.isclose(x[:, 0], scenario.gateway, rtol=0, atol=LENGTH_TOL_M)
        & np.isclose(x[:, -1], scenario.target, rtol=0, atol=LENGTH_TOL_M),
        axis=1,
    )
    feasible = (
        hop_los.all(1) & hop_in_range.all(1) & hop_rate_ok.all(1) & relay_altitude_ok.all(1)
        & relay_in_workspace.all(1) & ~pair_too_close.any((1, 2)) & endpoints_ok
    )
    c_bot = capacity.min(axis=1)
    if priors is None:
        move = np.full(k, np.nan)
    else:
        p = _finite_points(priors, "priors")
        if p.shape not in ((n + 2, 3), (k, n + 2, 3)):
            raise ChainError("priors", p.shape, f"must have shape ({n + 2}, 3) or ({k}, {n + 2}, 3)")
        move = np.linalg.norm(relays - np.broadcast_to(p, x.shape)[:, 1:-1], axis=2).mean(axis=1)

    return MetricsBatch(
        chains=x,
        hop_dist_m=hop_dist,
        hop_los=hop_los,
        hop_in_range=hop_in_range,
        hop_capacity_bps=capacity,
        hop_rate_ok=hop_rate_ok,
        relay_altitude_ok=relay_altitude_ok,
        relay_in_workspace=relay_in_workspace,
        pair_too_close=pair_too_close,
        min_separation_m=min_sep,
        endpoints_ok=endpoints_ok,
        blocked_pairs=blocked_pairs,
        feasible=feasible,
        c_bot_bps=c_bot,
        c_eff_bps=np.where(feasible, c_bot, 0.0),
        delay_s=ch.end_to_end_delay_s(capacity, axis=1),
        move_m=move,
        capacity_var_bps2=capacity.var(axis=1),
        d_max_m=hop_dist.max(axis=1),
        hop_dist_var_m2=hop_dist.var(axis=1),
        length_m=hop_dist.sum(axis=1),
    )


def _finite_points(points, field: str) -> np.ndarray:
    try:
        arr = np.array(points, dtype=float)
    except (TypeError, ValueError):
        raise ChainError(field, points, "must be an array of numbers") from None
    if arr.ndim < 2 or arr.shape[-1] != 3:
        raise ChainError(field, arr.shape, "must be points of shape (..., 3)")
    if not np.all(np.isfinite(arr)):
        raise ChainError(field, arr.tolist(), "must be finite")
    return arr


def _apart(value: float, limit: float) -> tuple[str, str]:
    """Both numbers with 3 decimals, or with as many more as it takes to tell them apart
    (a hop 1e-5 m over r_max must not read "13.500 m exceeds r_max 13.500 m")."""
    for decimals in range(3, 13):
        a, b = f"{value:.{decimals}f}", f"{limit:.{decimals}f}"
        if a != b:
            return a, b
    return f"{value!r}", f"{limit!r}"


def _node_namer(n: int):
    def name(i: int) -> str:
        return "gateway" if i == 0 else "target" if i == n + 1 else f"relay {i}"
    return name


def _building_label(scenario: Scenario, index: int) -> str:
    name = scenario.buildings[index].name
    return f"building {index}" + (f" ({name})" if name else "")
