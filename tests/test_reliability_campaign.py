"""The campaign's independent checker finds what the verifier finds, without the verifier."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import arm2air_opt as ao
from studies.reliability_campaign import independent_check

from conftest import detour_chain, wall_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_the_independent_check_accepts_a_feasible_chain_and_names_each_broken_constraint():
    scn = wall_scenario()
    good = detour_chain(scn)
    assert ao.evaluate(scn, good).feasible and independent_check(scn, good) == []
    straight = ao.straight_chain(scn)                       # through the wall
    assert any("inside building 0" in v for v in independent_check(scn, straight))
    low = good.copy()
    low[3, 2] = 1.0                                         # below the altitude corridor
    assert "altitude" in independent_check(scn, low)
    close = good.copy()
    close[2] = close[1] + [0.5, 0.0, 0.0]                   # closer than d_safe
    assert any(v.startswith("separation") for v in independent_check(scn, close))


def test_the_independent_check_keeps_the_clearance():
    scn = wall_scenario()
    chain = detour_chain(scn).copy()
    # hop 3 -> 4 along y = 60 + 0.1: within the 0.25 m clearance of the wall's y = 60 face
    chain[4, :2] = [44.0, 60.1]
    chain[5, :2] = [50.0, 60.1]
    assert not ao.evaluate(scn, chain).hop_los.all()
    assert any("inside building 0" in v for v in independent_check(scn, chain))


@pytest.mark.slow
def test_the_quick_campaign_runs_and_finds_no_crash(tmp_path):
    done = subprocess.run([sys.executable, "-m", "studies.reliability_campaign", "--quick", "--time-limit", "5",
                           "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["crashes"] == 0 and summary["rejected_by_independent_check"] == 0
    assert summary["solves"] == 18 and np.isfinite(summary["max_overrun_s"])


def test_more_seeds_draw_more_generated_maps_and_the_same_cities():
    from studies.reliability_campaign import _maps
    two, four = dict(_maps(False, 2)), dict(_maps(False, 4))
    assert set(two) < set(four)
    generated = [spec for spec in four.values() if "family" in spec]
    assert sorted({spec["seed"] for spec in generated}) == [101, 202, 303, 404]
    assert len(generated) == 4 * 3 * 3 * 4                     # families x scales x relay counts x seeds
    assert {k for k in four if "family" not in four[k]} == {k for k in two if "family" not in two[k]}
