"""The warm-start protocol: anything with ``propose(scenario) -> (N, 3)`` relay positions.

``arm2air_opt`` never imports the learned side. A package that provides a better default
start registers a factory under the entry-point group ``arm2air_opt.warm_starts``;
``default_warm_start()`` takes the first one that loads and falls back to the coarse chain.
"""

from __future__ import annotations

import warnings
from importlib.metadata import entry_points
from typing import Protocol, runtime_checkable

import numpy as np

from ._coarse import coarse_chain
from ._errors import InputError
from ._metrics import as_chain, straight_chain
from ._scenario import Scenario

__all__ = ["WarmStart", "StraightLineStart", "CoarseChainStart", "ChainStart", "default_warm_start",
           "propose_relays", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "arm2air_opt.warm_starts"


@runtime_checkable
class WarmStart(Protocol):
    """Maps a scenario to an (N, 3) array of relay positions (metres)."""

    def propose(self, scenario: Scenario) -> np.ndarray: ...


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


def default_warm_start() -> WarmStart:
    """The best start available: the first registered provider that loads, else the
    coarse chain."""
    for ep in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            return ep.load()()
        except Exception as exc:  # a broken optional provider must not break solve()
            warnings.warn(f"warm start {ep.name!r} unavailable ({exc}); trying the next", RuntimeWarning, stacklevel=2)
    return CoarseChainStart()
