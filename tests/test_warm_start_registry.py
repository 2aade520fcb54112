"""The entry-point warm start: the learned start is registered under
``arm2air_opt.warm_starts``, ``default_warm_start()`` loads it without a warning, and a broken
provider warns and hands over to the next one (or to the coarse chain)."""

from __future__ import annotations

import warnings
from importlib.metadata import EntryPoint, entry_points

import numpy as np
import pytest

import arm2air_opt as ao
import arm2air_opt.refine._warmstart as _warmstart
from conftest import wall_scenario

GROUP = ao.ENTRY_POINT_GROUP


def broken_factory():
    """A provider whose factory fails when called (its module imports fine)."""
    raise RuntimeError("checkpoint is corrupt")


def test_the_learned_start_is_registered():
    assert GROUP == "arm2air_opt.warm_starts"
    registered = {ep.name: ep.value for ep in entry_points(group=GROUP)}
    assert registered.get("transformer") == "arm2air_learn:default_learned_start", registered


def test_the_default_start_is_the_learned_one_and_loads_without_warnings():
    learn = pytest.importorskip("arm2air_learn")
    pytest.importorskip("torch")
    with warnings.catch_warnings():
        warnings.simplefilter("error")        # a fallback would warn: here that fails the test
        start = ao.default_warm_start()
        assert isinstance(start, learn.TransformerWarmStart), type(start).__name__
        scn = wall_scenario()
        relays = start.propose(scn)
    assert relays.shape == (scn.relays, 3) and np.all(np.isfinite(relays))


def _registry(monkeypatch, *points: EntryPoint) -> None:
    """Make these the group's entry points, as ``_warmstart`` sees them."""
    monkeypatch.setattr(_warmstart, "entry_points", lambda group: list(points) if group == GROUP else [])
    monkeypatch.setattr(_warmstart, "_registered", None)     # scanned again, from the points above


@pytest.mark.parametrize("value,why", [
    ("arm2air_no_such_module:factory", "No module named 'arm2air_no_such_module'"),
    ("test_warm_start_registry:no_such_name", "no_such_name"),
    ("test_warm_start_registry:broken_factory", "checkpoint is corrupt"),
])
def test_a_broken_provider_warns_and_falls_back_to_the_coarse_chain(monkeypatch, value, why):
    _registry(monkeypatch, EntryPoint("broken", value, GROUP))
    with pytest.warns(RuntimeWarning, match="warm start 'broken' unavailable") as caught:
        start = ao.default_warm_start()
    assert why in str(caught[0].message)
    assert isinstance(start, ao.CoarseChainStart)


def test_a_broken_provider_hands_over_to_the_next_registered_one(monkeypatch):
    pytest.importorskip("torch")
    learn = pytest.importorskip("arm2air_learn")
    _registry(monkeypatch, EntryPoint("transformer", "arm2air_learn:default_learned_start", GROUP),
              EntryPoint("a-broken", "test_warm_start_registry:broken_factory", GROUP))   # tried first (by name)
    with pytest.warns(RuntimeWarning, match="'a-broken' unavailable .*checkpoint is corrupt.*trying the next"):
        start = ao.default_warm_start()
    assert isinstance(start, learn.TransformerWarmStart)


def test_solve_uses_the_fallback_when_the_provider_is_broken(monkeypatch):
    _registry(monkeypatch, EntryPoint("broken", "test_warm_start_registry:broken_factory", GROUP))
    scn = wall_scenario()
    with pytest.warns(RuntimeWarning, match="unavailable"):
        res = ao.solve(scn, method="nlp", time_limit=60)
    # nlp polishes the start alone: from the coarse chain it reaches a verified chain
    assert res.feasible, res.message
    assert "warm_start" in res.timings_s


def _cold_registry(monkeypatch) -> list:
    """A default start not yet loaded in this process; the list records its loads."""
    loads: list = []

    def load():
        loads.append(1)
        return ao.StraightLineStart()

    monkeypatch.setattr(_warmstart, "_loaded_once", False)
    monkeypatch.setattr("arm2air_opt.refine._context.default_warm_start", load)
    return loads


def test_a_cold_default_start_is_not_loaded_when_less_than_its_allowance_is_left(monkeypatch):
    loads = _cold_registry(monkeypatch)
    res = ao.solve(wall_scenario(), method="nlp", time_limit=ao.COLD_LOAD_ALLOWANCE_S / 2)
    assert loads == []
    assert "not loaded in this process" in res.solver.warm_start_fallback, res.solver
    assert res.solver.warm_start == ao.CoarseChainStart.name
    assert res.feasible


def test_a_cold_default_start_is_loaded_when_the_limit_allows_it(monkeypatch):
    loads = _cold_registry(monkeypatch)
    res = ao.solve(wall_scenario(), method="nlp", time_limit=60)
    assert loads == [1]
    assert "warm_start_fallback" not in res.solver


def test_the_default_start_counts_as_loaded_once_default_warm_start_ran(monkeypatch):
    monkeypatch.setattr(_warmstart, "_loaded_once", False)
    _registry(monkeypatch)                     # nothing registered: the coarse chain
    assert not ao.default_warm_start_loaded()
    assert isinstance(ao.default_warm_start(), ao.CoarseChainStart)
    assert ao.default_warm_start_loaded()


def test_the_cli_loads_the_default_start_before_the_solve_clock(monkeypatch, tmp_path):
    from arm2air_opt._cli import main as cli

    monkeypatch.setattr(_warmstart, "_loaded_once", False)
    _registry(monkeypatch)
    scn_path = ao.save_scenario(wall_scenario(), tmp_path / "wall.json")
    out = tmp_path / "r.json"
    assert cli(["solve", str(scn_path), "--method", "nlp", "--time-limit", "1", "--out", str(out)]) == 0
    assert "warm_start_fallback" not in ao.Result.load(out).solver
    assert ao.default_warm_start_loaded()
