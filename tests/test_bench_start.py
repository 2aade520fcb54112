"""studies.bench_start: the side of a building a chain passes, the CPU time of helper
processes, and the quick run's tables against its own rows and the verifier."""

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import detour_chain, wall_scenario

import arm2air_opt as ao
from studies._start_metrics import passing_sides, tree_cpu_s
from studies._start_solves import START_NAMES, TIE

ROOT = Path(__file__).resolve().parents[1]
TOL = 1e-9


def test_passing_sides_of_the_wall():
    scn = wall_scenario()                   # g -> t along +x at y = 45; the wall spans y in [30, 60]
    around = detour_chain(scn)              # around the y = 60 end: left of the direction of travel
    mirrored = around.copy()
    mirrored[:, 1] = 90.0 - mirrored[:, 1]
    sides = passing_sides(scn, [around, mirrored, ao.straight_chain(scn)])
    assert sides.tolist() == [[1, -1, 0]]
    low = wall_scenario(buildings=(ao.Building.box([40.0, 30.0, 0.0], [50.0, 60.0, 2.0], "low"),))
    assert passing_sides(low, [around]).shape == (0, 1)         # the line passes over its roof


def test_passing_sides_takes_the_cut_at_the_crossing():
    # The footprint reaches y = 50 at x = 35 but only y = 48 at x = 45, where the line's
    # crossing (x in [35, 55]) has its middle: a chain at y = 49 there passes beside it.
    corners = [[35.0, 40.0], [35.0, 50.0], [55.0, 44.0], [55.0, 46.0]]
    wedge = ao.Building(parts=(ao.ConvexPolytope(np.array([[x, y, z] for x, y in corners for z in (0.0, 20.0)])),))
    scn = wall_scenario(buildings=(wedge,))
    chain = ao.straight_chain(scn)          # relays at x = 15, 25, ..., 75
    bump = np.sin(np.pi * np.arange(1, scn.relays + 1) / (scn.relays + 1))
    sides = []
    for height in (4.0, 2.0, -2.0, -4.0):   # y = 49, 47, 43, 41 at x = 45; the cut there is [42, 48]
        c = chain.copy()
        c[1:-1, 1] += height * bump
        sides.append(c)
    assert passing_sides(scn, sides).tolist() == [[1, 0, 0, -1]]


def test_tree_cpu_counts_a_live_child():
    if not list(Path("/proc/self/task").glob("*/children")):
        pytest.skip("no /proc/<pid>/task/<tid>/children on this system")
    spin = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.5: pass\ntime.sleep(30)"
    before, own = tree_cpu_s(), time.process_time()
    child = subprocess.Popen([sys.executable, "-c", spin])
    try:
        time.sleep(2.0)                     # it has spun and sleeps, alive and unreaped
        assert tree_cpu_s() - before >= 0.45
        assert time.process_time() - own < 0.2
    finally:
        child.kill()
        child.wait()


def _run(out: Path, *extra) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "studies.bench_start", "--quick", "--out", str(out), *extra]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_bad_flags_are_named():
    for flags, name in ((["--seed", "-1"], "--seed"), (["--time-limit", "0"], "--time-limit"),
                        (["--relays", "5,x"], "--relays"), (["--maps", "0", "--hard-maps", "0"], "--maps")):
        run = _run(Path("/nonexistent"), *flags)
        assert run.returncode != 0 and name in run.stderr, (flags, run.stderr)


def test_quick_run_tables_add_up(tmp_path):
    first = _run(tmp_path)
    assert first.returncode == 0, first.stderr
    rows = [json.loads(line) for line in (tmp_path / "rows.jsonl").read_text().splitlines()]
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["config"]["seed"] == 24 and info["config"]["quick"] and "torch" in info["packages"]
    assert info["host"] and info["date"] and len(info["config"]["load_average_end"]) == 3
    assert len(rows) == len(info["config"]["maps_drawn"]) == 4
    for r in rows:
        scn = ao.generate_city(r["family"], r["seed"], relays=r["relays"])
        every = {**r["starts"], "micp": r["micp"]}
        assert sorted(r["order"]) == sorted(START_NAMES)
        best = max(run["c_bot_bps"] for run in every.values())
        assert r["best_bps"] == best > 0
        assert ao.evaluate(scn, np.array(r["best_chain"])).c_eff_bps == pytest.approx(best, rel=1e-9)
        for run in every.values():
            assert run["quality"] == pytest.approx(run["c_bot_bps"] / best) and run["quality"] <= 1 + TOL
            assert run["feasible"] == (run["c_bot_bps"] > 0) and run["wall_s"] > 0 and run["cpu_s"] > 0
        top = max(r["starts"][s]["c_bot_bps"] for s in START_NAMES)
        assert r["starts"][r["winner"]]["c_bot_bps"] >= (1 - TIE) * top
        assert r["starts"]["learned"]["warm_start"] == "transformer"
        assert sum(r["model"]["probabilities"]) == pytest.approx(1.0, abs=1e-6)
    summary = list(csv.DictReader((tmp_path / "summary.csv").open()))
    sets = {"general": 3, "hard": 1}
    assert {(s["set"], s["start"]) for s in summary} == {(k, s) for k in sets for s in (*START_NAMES, "micp")}
    for name, maps in sets.items():
        part = [s for s in summary if s["set"] == name]
        assert all(int(s["maps"]) == maps for s in part)
        assert sum(int(s["wins"]) for s in part) == maps           # one winner per map, micp none
        for s in part:
            assert int(s["within_99"]) <= int(s["feasible"]) <= maps
            assert float(s["quality_worst"]) <= float(s["quality_median"]) <= 1 + TOL
            for col in ("wall", "cpu"):
                assert 0 < float(s[f"{col}_median_s"]) <= float(s[f"{col}_p90_s"]) + TOL
    model = list(csv.DictReader((tmp_path / "model.csv").open()))
    assert {m["set"] for m in model} == set(sets)
    for m in model:
        assert float(m["rmse_best_of_k_m"]) <= min(float(m["rmse_top1_m"]), float(m["rmse_first_m"])) + TOL
        assert int(m["side_top1"]) <= int(m["side_any_of_k"]) <= int(m["parts_in_way"])    # top-1 is one of K
        assert int(m["side_straight"]) <= int(m["parts_in_way"])
        assert int(m["side_top1"]) + int(m["side_top1_through"]) <= int(m["parts_in_way"])
        assert int(m["top1_closer"]) <= int(m["maps"]) and 0 < float(m["prob_min"]) <= float(m["prob_max"]) < 1
    again = _run(tmp_path)                  # resumes: every map is done, the same tables
    assert again.returncode == 0, again.stderr
    assert len((tmp_path / "rows.jsonl").read_text().splitlines()) == len(rows)
    assert list(csv.DictReader((tmp_path / "summary.csv").open())) == summary
