"""The topology search uses the budget before giving up: where its window holds no chain and
none is known, it widens up to the whole corridor model; a model without a chain ends
``infeasible`` with the reason, and the exact model confirms it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import arm2air_opt as ao

# Narrow on purpose: the regions the straight chain's own hops touch, no ring, and no lateral or
# overfly candidates, so that the first window holds no chain on the maps below.
NARROW = ao.RefineOptions(topology_steps=((0, 0),), lateral_samples=0, overfly_samples=0)


def _tight(family: str, seed: int, relays: int) -> ao.Scenario:
    """A generated map with fewer relays than it was drawn for (barely enough to span it)."""
    return dataclasses.replace(ao.generate_city(family, seed, relays=8), relays=relays)


def test_a_window_without_a_chain_widens_until_the_search_finds_one():
    for family, seed, relays in (("uniform", 68054682, 4), ("downtown", 90660991, 5)):
        scn = _tight(family, seed, relays)
        res = ao.solve(scn, warm_start=ao.StraightLineStart(), options=NARROW, time_limit=30)
        assert res.feasible and ao.evaluate(scn, res.chain).feasible, (family, res.status, res.message)
        searches = res.solver.mi
        assert searches[0]["status"] == "infeasible", searches[0]          # the first window holds none
        assert searches[-1]["status"] in ("optimal", "feasible", "timeout") and len(searches) >= 2
        assert searches[-1]["allowed_pairs"] > searches[0]["allowed_pairs"]
        assert res.solver.winner.startswith("topology search"), res.solver.winner


def test_a_corridor_model_without_a_chain_ends_infeasible_and_the_exact_model_agrees():
    scn = _tight("downtown", 64313892, 4)
    assert np.linalg.norm(scn.target - scn.gateway) <= scn.n_hops * scn.r_max     # range alone allows a chain
    res = ao.solve(scn, time_limit=30)
    assert res.status is ao.Status.INFEASIBLE, (res.status, res.message)
    assert "no chain of the corridor model" in res.message
    assert ao.solve(scn, method="micp", backend="scip", time_limit=30).status is ao.Status.INFEASIBLE


def test_with_a_feasible_chain_each_search_keeps_to_the_gain_limit(monkeypatch):
    scn = ao.generate_city("downtown", 82714671, relays=7)      # a fresh map whose default solve searches
    asked = []
    real_mi = ao.SolveContext.mi

    def mi(self, problem, backend, time_limit=None, options=None, compact=False):
        asked.append((time_limit, "cutoff" in (options or {})))
        return real_mi(self, problem, backend, time_limit=time_limit, options=options, compact=compact)

    monkeypatch.setattr(ao.SolveContext, "mi", mi)
    for limit in (0.2, None):
        asked.clear()
        res = ao.solve(scn, time_limit=30, options=ao.RefineOptions(topology_gain_limit_s=limit))
        assert res.feasible and res.solver.topology_search and asked, (res.status, res.message)
        assert all(cutoff for _, cutoff in asked)           # a search for a gain: a chain was known
        if limit is None:
            assert all(t > 5.0 for t, _ in asked), asked      # the time left, less the polish's reserve
        else:
            assert all(t <= limit for t, _ in asked), asked


def test_the_gain_limit_is_checked():
    for bad in (0, -1.0, True, "1"):
        with pytest.raises(ao.InputError, match="topology_gain_limit_s"):
            ao.RefineOptions(topology_gain_limit_s=bad)
    assert ao.RefineOptions(topology_gain_limit_s=None).topology_gain_limit_s is None


def test_with_a_feasible_chain_a_model_too_large_is_not_searched(monkeypatch):
    from arm2air_opt.refine import _pipeline
    scn = ao.generate_city("downtown", 82714671, relays=7)
    searched = ao.solve(scn, time_limit=30)
    assert searched.solver.topology_search and searched.solver.mi
    pairs = max(m["allowed_pairs"] for m in searched.solver.mi)
    monkeypatch.setattr(_pipeline, "_MAX_GAIN_SEARCH_PAIRS", pairs - 1)
    res = ao.solve(scn, time_limit=30)
    assert res.feasible and res.solver.topology_search and not res.solver.mi, res.solver.mi
