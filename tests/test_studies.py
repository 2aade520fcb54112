"""Studies run end to end on small inputs, write their files, and resume without duplicates."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from studies._runs import ResultsTable

ROOT = Path(__file__).resolve().parents[1]


def test_map_survey_writes_results_and_resumes(tmp_path):
    cmd = [sys.executable, "-m", "studies.map_survey", "--maps", "2", "--out", str(tmp_path), "--figure-maps", "1"]
    first = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    for name in ("results.csv", "summary.csv", "capacity.png", "chains.png", "run.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert len(rows) == 4 and {r["method"] for r in rows} == {"straight-line", "coarse-grid"}
    assert all(r["feasible"] == "True" for r in rows if r["method"] == "coarse-grid")
    assert all(r["feasible"] == "False" for r in rows if r["method"] == "straight-line")
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["config"]["maps"] == 2 and "numpy" in info["packages"] and info["host"]
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert len(list(csv.DictReader((tmp_path / "results.csv").open()))) == 4


def test_warmstart_study_writes_its_table_and_resumes(tmp_path):
    cmd = [sys.executable, "-m", "studies.warmstart", "--maps", "1", "--backends", "scip", "--out", str(tmp_path)]
    first = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    for name in ("results.csv", "summary.csv", "warmstart.png", "run.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    starts = {r["start"] for r in rows}
    assert {"cold-micp/scip", "cold-nlp", "warm-coarse", "fixed-assignment"} <= starts
    micp = next(r for r in rows if r["start"] == "cold-micp/scip")
    assert micp["feasible"] == "True" and float(micp["gap_pct"]) < 0.2       # its free hops reach the best
    # Nothing reported feasible has a zero bottleneck; the yardstick is the best chain known.
    for r in rows:
        assert (r["feasible"] == "True") == (float(r["c_bot_mbps"]) > 0)
        assert float(r["gap_pct"]) >= 0.0, r
    assert min(float(r["gap_pct"]) for r in rows) == 0.0
    assert "median time s" in first.stdout
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert len(list(csv.DictReader((tmp_path / "results.csv").open()))) == len(rows)


def test_tune_refine_chooses_a_slack_and_resumes(tmp_path):
    cmd = [sys.executable, "-m", "studies.tune_refine", "--maps", "1", "--slacks", "0,0.05",
           "--learned-slacks", "off,0.02", "--overfly-samples", "0,2", "--out", str(tmp_path)]
    first = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    rows = list(csv.DictReader((tmp_path / "results.csv").open()))
    assert {(r["criterion"], r["slack"]) for r in rows} == {("quality", "0"), ("quality", "0.05"),
                                                             ("learned", "off"), ("learned", "0.02"),
                                                             ("overfly", "0"), ("overfly", "2")}
    assert all(r["feasible"] == "True" for r in rows)
    for option in ("quality_slack", "learned_slack", "overfly_samples"):
        assert f"chosen {option} = " in first.stdout
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and len(list(csv.DictReader((tmp_path / "results.csv").open()))) == 6
    bad = subprocess.run(cmd[:-2] + ["--overfly-samples", "2,x", "--out", str(tmp_path / "bad")], cwd=ROOT,
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "--overfly-samples" in bad.stderr and "'x'" in bad.stderr


def test_tune_rank_prints_each_order_and_adopts_a_weight(tmp_path):
    cmd = [sys.executable, "-m", "studies.tune_rank", "--maps", "2", "--violation", "0,0.3", "--bound", "0",
           "--surprise", "0,1", "--teachers", "pipeline", "--workers", "1", "--out", str(tmp_path)]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader((tmp_path / "summary.csv").open()))
    assert [(r["order"], r["violation"], r["surprise"]) for r in rows] == [
        ("score head", "", ""), ("geometric", "0.0", "0.0"), ("geometric", "0.0", "1.0"),
        ("geometric", "0.3", "0.0"), ("geometric", "0.3", "1.0")]
    assert all(r["maps"] == "2" and float(r["top1_rmse_m"]) > 0 for r in rows)
    best = min(rows[1:], key=lambda r: (float(r["top1_rmse_m"]), float(r["violation"]), float(r["surprise"])))
    assert (f"adopted: rank_violation_weight = {float(best['violation']):g}, rank_bound_weight = 0, "
            f"rank_surprise_weight = {float(best['surprise']):g}") in run.stdout
    assert (tmp_path / "run.json").exists()


def test_tune_refine_adopts_the_fewest_searches_then_the_smallest_slack():
    from studies.tune_refine import choose

    row = lambda slack, within, gap, topology, time: {"slack": slack, "within": within, "gap_max": gap,
                                                       "topology": topology, "time_median": time}
    rows = [row("off", 1.0, 0.5, 12, 0.10), row("0", 1.0, 0.5, 11, 0.20), row("0.01", 1.0, 0.5, 10, 0.30),
            row("0.02", 1.0, 0.5, 10, 0.05), row("0.03", 0.90, 0.5, 2, 0.01)]
    assert choose(rows, 0.95)["slack"] == "0.01"          # not the fastest 0.02, not the inaccurate 0.03
    assert choose(rows[:1] + [row("0", 1.0, 0.5, 12, 0.01)], 0.95)["slack"] == "off"   # a tie trusts nothing
    short = [row("0.02", 0.80, 2.0, 3, 0.1), row("0.03", 0.90, 4.0, 1, 0.1), row("0.05", 0.90, 3.5, 0, 0.1)]
    assert choose(short, 0.95)["slack"] == "0.05"          # none reaches the quota: the most accurate


def test_results_table_refuses_a_file_with_other_columns(tmp_path):
    path = tmp_path / "r.csv"
    table = ResultsTable(path, ["a", "b"], ["a"])
    table.add({"a": 1, "b": 2})
    assert ResultsTable(path, ["a", "b"], ["a"]).has(a=1)
    with pytest.raises(ValueError, match="columns"):
        ResultsTable(path, ["a", "c"], ["a"])


@pytest.mark.slow  # a benchmark run (about 30 s); the bounds' soundness is also tested in test_*_bound.py
def test_bench_bounds_prints_each_certificate_and_finds_none_above_the_reference():
    cmd = [sys.executable, "-m", "studies.bench_bounds", "--splits", "planning-test", "--maps", "1",
           "--sweeps", "1,2", "--rounds", "20"]
    run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    for name in ("straight line", "detour", "region graph x1", "region graph x2", "relaxation"):
        assert name in run.stdout
    assert "UNSOUND" not in run.stdout and "(1 maps, 0 skipped)" in run.stdout
    bad = subprocess.run(cmd[:-4] + ["--sweeps", "0"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "--sweeps" in bad.stderr


@pytest.mark.slow  # two worker processes that load the learned start (about 8 s)
def test_bench_compare_of_a_checkout_with_itself_gives_the_same_chains(capsys):
    from studies import bench_compare

    root = str(Path(__file__).resolve().parents[1])
    assert bench_compare.main([root, root, "--maps", "2", "--relays", "5", "--seed", "5"]) == 0
    out = capsys.readouterr().out
    assert "relays [5], 2 maps" in out and "bottleneck new / old: 1.00000 to 1.00000" in out
    with pytest.raises(SystemExit, match="old"):
        bench_compare.main(["/nonexistent-checkout"])
