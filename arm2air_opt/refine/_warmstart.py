"""The warm-start protocol: anything with ``propose(scenario) -> (N, 3)`` relay positions.

A start that knows more may also offer ``proposals(scenario) -> Proposals``: several chains,
best ranked first, and an estimate of the optimum's longest hop. The refinement polishes
them in rank order, and may let the estimate stand in for a bound in its quality gate
(then the result says that the gate was learned, not certified).

``arm2air_opt`` never imports the learned side. A package that provides a better default
start registers a factory under the entry-point group ``arm2air_opt.warm_starts``;
``default_warm_start()`` takes the first one that loads and falls back to the coarse chain.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Protocol, runtime_checkable

import numpy as np

from .._errors import InputError
from ..scene._metrics import as_chain, straight_chain
from ..scene._scenario import Scenario
from ._coarse import coarse_chain

__all__ = ["WarmStart", "Proposals", "StraightLineStart", "CoarseChainStart", "ChainStart", "default_warm_start",
           "default_warm_start_loaded", "propose_relays", "propose_all", "ENTRY_POINT_GROUP", "COLD_LOAD_ALLOWANCE_S"]

ENTRY_POINT_GROUP = "arm2air_opt.warm_starts"


@runtime_checkable
class WarmStart(Protocol):
    """Maps a scenario to an (N, 3) array of relay positions (metres)."""

    def propose(self, scenario: Scenario) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Proposals:
    """Ranked starts of one scenario: ``relays`` (K, N, 3) metres, best first, with a
    ``labels`` entry each; ``longest_hop_estimate_m``: the start's estimate of the optimal
    chain's longest hop (metres), or None. An estimate is not a bound. ``probabilities``
    (K,): the start's own probability of each proposal, or None."""

    relays: np.ndarray
    labels: tuple[str, ...]
    longest_hop_estimate_m: float | None = None
    probabilities: np.ndarray | None = None


class StraightLineStart:
    """Relays evenly spaced on the gateway-target segment: the cold start."""

    name = "straight-line"

    def propose(self, scenario: Scenario) -> np.ndarray:
        return straight_chain(scenario)[1:-1]


class CoarseChainStart:
    """The coarse grid chain (``coarse_chain``); the straight line when it finds none."""

    name = "coarse-grid"

    def propose(self, scenario: Scenario) -> np.ndarray:
        res = coarse_chain(scenario)
        return res.chain[1:-1] if res.chain is not None else straight_chain(scenario)[1:-1]


class ChainStart:
    """A fixed chain given by the caller: (N, 3) relays or the (N+2, 3) chain."""

    name = "given-chain"

    def __init__(self, chain, name: str | None = None):
        self._chain = np.asarray(chain, dtype=float)
        if name is not None:
            self.name = name

    def propose(self, scenario: Scenario) -> np.ndarray:
        return as_chain(scenario, self._chain)[1:-1]


def propose_relays(warm_start, scenario: Scenario) -> np.ndarray:
    """Call the start and check what it returns: finite, shape (N, 3)."""
    if not isinstance(warm_start, WarmStart):
        raise InputError("warm_start", type(warm_start).__name__, "needs a propose(scenario) method")
    relays = np.asarray(warm_start.propose(scenario), dtype=float)
    if relays.shape != (scenario.relays, 3) or not np.all(np.isfinite(relays)):
        raise InputError("warm_start", f"shape {relays.shape}",
                         f"propose() must return finite relays of shape ({scenario.relays}, 3)")
    return relays


def propose_all(warm_start, scenario: Scenario) -> Proposals:
    """The start's ranked ``proposals`` where it has them (checked: finite, (K, N, 3), one
    label each, a positive estimate or None, K probabilities in [0, 1] or None), else its one
    ``propose`` as a single proposal."""
    if not callable(getattr(warm_start, "proposals", None)):
        return Proposals(propose_relays(warm_start, scenario)[None], ("warm start",))
    got = warm_start.proposals(scenario)
    if not isinstance(got, Proposals):
        raise InputError("warm_start", type(got).__name__, "proposals() must return a Proposals")
    relays = np.asarray(got.relays, dtype=float)
    if relays.ndim != 3 or relays.shape[0] < 1 or relays.shape[1:] != (scenario.relays, 3) \
            or not np.all(np.isfinite(relays)):
        raise InputError("warm_start", f"shape {relays.shape}",
                         f"proposals() must hold finite relays of shape (K >= 1, {scenario.relays}, 3)")
    if len(got.labels) != len(relays):
        raise InputError("warm_start", len(got.labels), f"proposals() needs one label per chain ({len(relays)})")
    est = got.longest_hop_estimate_m
    if est is not None and not (np.isfinite(est) and est > 0):
        raise InputError("warm_start", est, "proposals()' longest_hop_estimate_m must be a positive number or None")
    probs = got.probabilities
    if probs is not None:
        probs = np.asarray(probs, dtype=float)
        if probs.shape != (len(relays),) or not np.all((probs >= 0) & (probs <= 1)):
            raise InputError("warm_start", probs.tolist(),
                             f"proposals()' probabilities must be {len(relays)} numbers in [0, 1] or None")
    return Proposals(relays, tuple(str(x) for x in got.labels), None if est is None else float(est), probs)


# A provider's first load in a process imports its libraries, which no deadline can interrupt
# (the learned start: mostly torch's import, about 2 s); later calls take microseconds (the
# scan below is kept, the provider caches itself). The allowance leaves room above that.
COLD_LOAD_ALLOWANCE_S = 3.0
_loaded_once = False
# The group's entry points, by name, scanned once per process: the scan reads every installed
# distribution's metadata (as costly as a forward pass of the model).
_registered: list | None = None


def _registered_providers() -> list:
    global _registered
    if _registered is None:
        _registered = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name)
    return _registered


def default_warm_start() -> WarmStart:
    """The best start available: the first registered provider that loads, else the
    coarse chain."""
    global _loaded_once
    for ep in _registered_providers():
        try:
            start = ep.load()()
        except Exception as exc:  # a broken optional provider must not break solve()
            warnings.warn(f"warm start {ep.name!r} unavailable ({exc}); trying the next", RuntimeWarning, stacklevel=2)
            continue
        _loaded_once = True
        return start
    _loaded_once = True
    return CoarseChainStart()


def default_warm_start_loaded() -> bool:
    """Whether ``default_warm_start()`` has run in this process, so that calling it again
    costs milliseconds, not the first load's imports (see ``COLD_LOAD_ALLOWANCE_S``)."""
    return _loaded_once
