"""The command line, run as a user would: ``python -m arm2air_opt ...`` in a subprocess."""

import json
import subprocess
import sys

import pytest

import arm2air_opt as ao


def run(*args, cwd):
    return subprocess.run([sys.executable, "-m", "arm2air_opt", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def downtown7(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cli")
    done = run("generate", "--family", "downtown", "--seed", 7, "--out", "s.json", cwd=folder)
    assert done.returncode == 0, done.stderr
    return folder


def test_generate_writes_the_same_map_as_the_library(downtown7):
    assert ao.load_scenario(downtown7 / "s.json") == ao.generate_city("downtown", 7)


def test_evaluate_straight_line_names_the_blocked_hops(downtown7):
    done = run("evaluate", "s.json", "--straight-line", cwd=downtown7)
    assert done.returncode == 0, done.stderr
    m = ao.evaluate(ao.generate_city("downtown", 7), ao.straight_chain(ao.generate_city("downtown", 7)))
    blocked = [h for h in range(len(m.hop_los)) if not m.hop_los[h]]
    assert blocked and "feasible            NO" in done.stdout
    for h in blocked:
        assert f"hop {h} (" in done.stdout and "no line of sight, blocked by building" in done.stdout


def test_evaluate_json_is_a_result_with_the_documented_keys(downtown7):
    done = run("evaluate", "s.json", "--coarse", "--json", cwd=downtown7)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert {"method", "status", "chain", "metrics", "timings_s", "solver"} <= set(data)
    assert data["status"] == "feasible" and len(data["chain"]) == 9
    for key in ("feasible", "c_bot_bps", "c_eff_bps", "delay_s", "move_m", "d_max_m", "length_m",
                "hop_los", "hop_dist_m", "hop_capacity_bps"):
        assert key in data["metrics"]
    (downtown7 / "coarse.json").write_text(done.stdout)
    again = run("evaluate", "s.json", "--chain", "coarse.json", "--prior", "coarse.json", cwd=downtown7)
    assert again.returncode == 0 and "feasible            yes" in again.stdout
    assert "Move (mean)         0.000 m" in again.stdout


def test_evaluate_accepts_a_plain_list_of_points(downtown7):
    scn = ao.load_scenario(downtown7 / "s.json")
    (downtown7 / "pts.json").write_text(json.dumps(ao.straight_chain(scn)[1:-1].tolist()))
    done = run("evaluate", "s.json", "--chain", "pts.json", "--json", cwd=downtown7)
    assert done.returncode == 0 and json.loads(done.stdout)["status"] == "infeasible"


def test_plot_writes_a_png(downtown7):
    done = run("plot", "s.json", "--straight-line", "--coarse", "--out", "fig/s.png", cwd=downtown7)
    assert done.returncode == 0, done.stderr
    assert (downtown7 / "fig" / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_generate_a_split(tmp_path):
    done = run("generate", "--split", "planning-test", "--out", "maps", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert len(list((tmp_path / "maps").glob("planning-test_*_highclutter_*.json"))) == 9


@pytest.mark.parametrize("args,needle", [
    (("evaluate", "missing.json", "--straight-line"), "missing.json"),
    (("evaluate", "bad.json", "--straight-line"), "file: is not valid JSON"),
    (("generate", "--family", "grid"), "--family"),
    (("evaluate", "s.json"), "--chain"),
    (("evaluate", "s.json", "--bogus"), "unrecognized arguments"),   # argparse's own usage error
    (("solve",), "required"),
])
def test_errors_are_one_line_with_exit_status_2(tmp_path, downtown7, args, needle):
    (downtown7 / "bad.json").write_text("[1, 2")
    done = run(*args, cwd=downtown7)
    lines = done.stderr.splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], done.stderr
    assert done.stdout == ""


@pytest.mark.parametrize("command", ["generate", "import-cityjson", "evaluate", "solve", "plot"])
def test_help(command, tmp_path):
    done = run(command, "--help", cwd=tmp_path)
    assert done.returncode == 0 and "usage:" in done.stdout


def test_solve_times_the_reading_of_the_scenario_within_its_limit(downtown7):
    scn = ao.load_scenario(downtown7 / "s.json")
    ao.save_scenario(scn, downtown7 / "s.npz")  # the compact form solves like the readable one
    done = run("solve", "s.npz", "--out", "r.json", "--method", "micp", "--time-limit", 30, cwd=downtown7)
    assert done.returncode == 0, done.stderr
    res = ao.Result.from_json((downtown7 / "r.json").read_text())
    assert 0 < res.timings_s["load"] < res.timings_s["total"] <= 30
    assert res.timings_s["total"] >= res.timings_s["load"] + res.timings_s.get("corridors", 0.0)
    done = run("solve", "s.json", "--out", "late.json", "--method", "micp", "--time-limit", 1e-6, cwd=downtown7)
    late = ao.Result.from_json((downtown7 / "late.json").read_text())
    assert done.returncode == 1 and late.status == ao.Status.TIMEOUT
    assert "while reading the files" in late.message and late.timings_s["total"] == late.timings_s["load"]
