"""Maps no split holds: the benchmarks' held-out draws, so that a figure is not one the
project was tuned on."""

from __future__ import annotations

import numpy as np

import arm2air_opt as ao

__all__ = ["FRESH_SEED_RANGE", "fresh_maps"]

# Every split's seeds lie far below this range (see arm2air_opt.SPLITS).
FRESH_SEED_RANGE = (10**7, 10**8)
_MAX_REDRAWS = 8        # each refused draw already tried many layouts; settings that fail this often never fit


def fresh_maps(count: int, seed: int, families=ao.FAMILIES, **generate) -> list[ao.Scenario]:
    """``count`` generated maps, ``families`` in turn, their seeds drawn from ``seed`` in
    ``FRESH_SEED_RANGE``; a draw the generator refuses is redrawn, at most ``_MAX_REDRAWS``
    times in a row. ``generate``: further arguments of ``generate_city`` (``relays=``, ...)."""
    rng = np.random.default_rng(seed)
    maps, refused = [], []
    while len(maps) < count:
        family = families[len(maps) % len(families)]
        try:
            maps.append(ao.generate_city(family, int(rng.integers(*FRESH_SEED_RANGE)), **generate))
            refused.clear()
        except ao.ScenarioError as exc:
            refused.append(exc)
            if len(refused) >= _MAX_REDRAWS:
                raise ao.ScenarioError("family", family, f"gave no map in {_MAX_REDRAWS} draws with {generate}; "
                                                         f"the last said: {exc}") from None
    return maps
