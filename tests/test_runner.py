"""The study runner: a study killed with SIGKILL resumes without losing or doubling a row, a
torn row is dropped and redone, a segfault, an exception and a hang become rows, other
options or other code make new rows, every executor (in this process, local workers, Ray)
gives the same rows, and the OMPL export goes through OMPL's own script into its database."""

from __future__ import annotations

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from studies._executors import THREAD_ENV
from studies._probe import METHODS, probe_tasks
from studies._runs import Task, run_tasks
from studies._store import ROWS_FILE, Store, StoreBusy

ROOT = Path(__file__).resolve().parents[1]


def _lines(folder: Path) -> list[bytes]:
    path = folder / ROWS_FILE
    return path.read_bytes().splitlines(keepends=True) if path.exists() else []


def _ids(folder: Path) -> list[str]:
    return [json.loads(line)["id"] for line in _lines(folder)]


def _same_output(a: dict, b: dict) -> bool:
    """Two rows of one task agree on everything but the clock."""
    drop = ("time_s",)
    return {k: v for k, v in a["out"].items() if k not in drop} == {k: v for k, v in b["out"].items() if k not in drop}


def _workers_of(pid: int) -> list[int]:
    """Live worker processes that ``pid`` started (a worker's last argument is its parent's pid)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().split(")")[-1].split()[0]
        except OSError:
            continue
        if b"studies._worker" in argv and argv[-2:-1] == [str(pid).encode()] and state != "Z":
            found.append(int(entry.name))
    return found


def test_a_rerun_after_a_change_to_the_code_computes_new_rows(tmp_path, monkeypatch):
    import studies._runs as runs

    first = run_tasks(probe_tasks(2, sleep_s=0.0), tmp_path, executor="inline")
    monkeypatch.setattr(runs, "code_digest", lambda: "other code")
    again = run_tasks(probe_tasks(2, sleep_s=0.0), tmp_path, executor="inline")
    assert not {r["id"] for r in again} & {r["id"] for r in first}
    assert {r["options_key"] for r in again} == {r["options_key"] for r in first}   # same options, new code
    assert len(_lines(tmp_path)) == 8                                               # the old rows are kept


def test_the_code_digest_follows_the_packages_files_and_not_their_caches(tmp_path, monkeypatch):
    import studies._runs as runs

    package = tmp_path / "digestpkg"
    (package / "__pycache__").mkdir(parents=True)
    (package / "__init__.py").write_text("X = 1\n")
    (package / "data.json").write_text("{}")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(runs, "_CODE_PACKAGES", ("digestpkg",))
    digest = runs.code_digest.__wrapped__           # uncached: each call reads the files
    before = digest()
    assert len(before) == 16 and digest() == before
    (package / "__pycache__" / "__init__.cpython-311.pyc").write_bytes(b"compiled")
    assert digest() == before                       # a cache is not code
    (package / "data.json").write_text('{"k": 1}')
    assert digest() != before                       # shipped data is
    (package / "data.json").write_text("{}")
    assert digest() == before
    (package / "__init__.py").write_text("X = 2\n")
    assert digest() != before


def test_a_study_killed_mid_run_resumes_without_losing_or_doubling_rows(tmp_path):
    maps, sleep = 10, 0.3
    cmd = [sys.executable, "-m", "studies._probe", "--maps", str(maps), "--sleep", str(sleep), "--workers", "2",
           "--out", str(tmp_path)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(_lines(tmp_path)) < 4 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "the study ended before it could be killed"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    before = _lines(tmp_path)
    whole = b"".join(before)
    whole = whole[: whole.rfind(b"\n") + 1]
    n_before = whole.count(b"\n")
    assert 4 <= n_before < 2 * maps
    # The workers die with their study.
    deadline = time.monotonic() + 10
    while _workers_of(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _workers_of(proc.pid) == []

    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    after = (tmp_path / ROWS_FILE).read_bytes()
    assert after.startswith(whole)                        # rows written before the kill are kept as they were
    ids = _ids(tmp_path)
    expected = {t.id for t in probe_tasks(maps, sleep_s=sleep)}
    assert len(ids) == len(set(ids)) == 2 * maps and set(ids) == expected
    rows = [json.loads(line) for line in _lines(tmp_path)]
    assert all(r["status"] == "feasible" and r["error"] == "" and r["out"]["feasible"] for r in rows)
    # A third run finds everything done and writes nothing.
    third = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert third.returncode == 0 and (tmp_path / ROWS_FILE).read_bytes() == after


@pytest.mark.parametrize("damage", ["half a line", "bad json line"])
def test_a_torn_last_row_is_dropped_and_its_task_redone(tmp_path, damage):
    tasks = probe_tasks(3)
    rows = run_tasks(tasks, tmp_path, executor="inline")
    lines = _lines(tmp_path)
    assert len(lines) == 6 and [r["id"] for r in rows] == [t.id for t in tasks]
    last = lines[-1]
    torn = last[: len(last) // 2] if damage == "half a line" else b'{"id": "x", "status": \n'
    (tmp_path / ROWS_FILE).write_bytes(b"".join(lines[:-1]) + torn)
    again = run_tasks(tasks, tmp_path, executor="inline")
    lines2 = _lines(tmp_path)
    assert lines2[:-1] == lines[:-1]                         # the whole rows are untouched
    assert [json.loads(line)["id"] for line in lines2] == [t.id for t in tasks]   # redone, not glued
    assert json.loads(lines2[-1])["finished"] >= json.loads(last)["finished"]
    assert [r["id"] for r in again] == [t.id for t in tasks]
    assert all(r["status"] == "feasible" for r in again)


def test_a_segfault_an_exception_and_a_hang_become_rows(tmp_path):
    tasks = probe_tasks(4, faults={1: "segv", 2: "raise", 3: "hang"}, budget_s=3.0)
    rows = run_tasks(tasks, tmp_path, executor="local", workers=2)
    by_map = {}
    for r in rows:
        by_map.setdefault(r["map"], []).append(r)
    assert len(rows) == 8 and len(_lines(tmp_path)) == 8
    assert all(r["status"] == "feasible" and r["out"]["feasible"] for r in by_map["probe/000"])
    assert all(r["status"] == "failed" and "SIGSEGV" in r["error"] and r["out"] is None for r in by_map["probe/001"])
    assert all(r["status"] == "failed" and "RuntimeError" in r["error"] for r in by_map["probe/002"])
    assert all(r["status"] == "timeout" and "budget" in r["error"] for r in by_map["probe/003"])
    assert "Fatal Python error: Segmentation fault" in (tmp_path / "workers.log").read_text(errors="replace")
    # A failed task stays done on a rerun, and runs again when asked.
    assert run_tasks(tasks[:4], tmp_path, executor="inline") == rows[:4]
    retried = run_tasks(tasks[4:6], tmp_path, executor="inline", retry_failed=True)     # the raising ones
    assert [r["id"] for r in retried] == [t.id for t in tasks[4:6]] and all(r["status"] == "failed" for r in retried)
    assert len(_lines(tmp_path)) == 10 and len(set(_ids(tmp_path))) == 8       # a retried row replaces the old


def test_a_rerun_with_other_options_computes_new_rows_and_keeps_the_old(tmp_path):
    first = run_tasks(probe_tasks(2, sleep_s=0.0), tmp_path, executor="inline")
    lines = _lines(tmp_path)
    other = run_tasks(probe_tasks(2, sleep_s=0.01), tmp_path, executor="inline")
    assert {r["options_key"] for r in other}.isdisjoint({r["options_key"] for r in first})
    assert not {r["id"] for r in other} & {r["id"] for r in first}
    assert _lines(tmp_path)[:4] == lines and len(_lines(tmp_path)) == 8
    info = json.loads((tmp_path / "run.json").read_text())
    assert {r["options_key"] for r in other} <= set(info["tasks"]["options"])
    # The first options again: their rows are found, nothing is computed.
    assert run_tasks(probe_tasks(2, sleep_s=0.0), tmp_path, executor="inline") == first
    assert len(_lines(tmp_path)) == 8


def test_follow_up_tasks_run_after_their_row_and_are_found_on_rerun(tmp_path):
    tasks = probe_tasks(2)

    def follow(row):
        if row["method"] != "straight":
            return []
        return [Task("probe", row["map"], "again", "studies._probe:probe_task", seed=row["seed"],
                     options={"sleep_s": 0.0}, data={"scenario": t.data["scenario"]})
                for t in tasks if t.id == row["id"]]

    rows = run_tasks(tasks, tmp_path, executor="local", workers=2, follow=follow)
    assert len(rows) == 6 and sum(r["method"] == "again" for r in rows) == 2
    assert run_tasks(tasks, tmp_path, executor="inline", follow=follow) == rows
    assert len(_lines(tmp_path)) == 6


def test_local_workers_give_the_rows_of_this_process_and_pin_threads(tmp_path):
    tasks = probe_tasks(3)
    inline = run_tasks(tasks, tmp_path / "inline", executor="inline")
    local = run_tasks(tasks, tmp_path / "local", executor="local", workers=2)
    assert [r["id"] for r in local] == [r["id"] for r in inline]
    assert all(_same_output(a, b) for a, b in zip(inline, local))
    assert {r["executor"] for r in local} == {"local"} and len({r["pid"] for r in local}) == 2
    probe = [Task("probe", "threads", "threads", "studies._probe:threads_task", options={"torch": True})]
    out = run_tasks(probe, tmp_path / "threads", executor="local", workers=1)[0]["out"]
    assert out["env"] == THREAD_ENV
    assert out["torch_threads"] in (None, 1)


def test_the_folder_is_written_by_one_run_at_a_time(tmp_path):
    with Store(tmp_path):
        with pytest.raises(StoreBusy, match="another run"):
            run_tasks(probe_tasks(1), tmp_path, executor="inline")


def test_tasks_are_plain_data():
    with pytest.raises(ValueError, match="fn"):
        Task("s", "m", "x", "no_colon")
    with pytest.raises(ValueError, match="options"):
        Task("s", "m", "x", "a:b", options={"f": object()})
    with pytest.raises(ValueError, match="budget_s"):
        Task("s", "m", "x", "a:b", budget_s=0)
    a, b = Task("s", "m", "x", "a:b", options={"k": (1, 2)}), Task("s", "m", "x", "a:b", options={"k": [1, 2]})
    assert a.id == b.id and Task("s", "m", "x", "a:b", options={"k": [1, 3]}).id != a.id


def test_the_ray_executor_runs_the_same_tasks_on_a_local_instance(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'arm2air[ray]')")
    tasks = probe_tasks(3, faults={2: "segv"})
    inline = run_tasks(tasks[:4], tmp_path / "inline", executor="inline")
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        rows = run_tasks(tasks, tmp_path / "ray", executor="ray")
    finally:
        ray.shutdown()
    assert [r["id"] for r in rows] == [t.id for t in tasks]
    assert {r["executor"] for r in rows} == {"ray"}
    assert all(_same_output(a, b) for a, b in zip(inline, rows[:4]))
    assert all(r["status"] == "failed" and "Worker" in r["error"] for r in rows[4:])


def test_the_ompl_export_becomes_an_ompl_benchmark_database(tmp_path):
    pytest.importorskip("ompl", reason="ompl is not installed (the learn extra)")
    script = shutil.which("ompl_benchmark_statistics", path=str(Path(sys.executable).parent))
    if script is None:
        pytest.skip("the ompl wheel's ompl_benchmark_statistics script is not installed")
    run = tmp_path / "run"
    rows = run_tasks(probe_tasks(3), run, executor="inline")
    log, db = tmp_path / "probe.log", tmp_path / "probe.db"
    exported = subprocess.run([sys.executable, "-m", "studies.ompl_export", str(run), "--out", str(log)],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert exported.returncode == 0, exported.stderr
    made = subprocess.run([script, str(log), "-d", str(db)], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert made.returncode == 0, made.stderr + made.stdout
    con = sqlite3.connect(db)
    try:
        columns = {c[1] for c in con.execute("PRAGMA table_info(runs)")}
        assert {"time", "solved", "status", "map", "seed", "c_bot_mbps", "delay_ms", "length_m", "d_max_m"} <= columns
        got = con.execute("SELECT plannerConfigs.name, runs.map, runs.seed, runs.time, runs.solved, enums.description, "
                          "runs.c_bot_mbps, runs.length_m FROM runs JOIN plannerConfigs ON runs.plannerid = "
                          "plannerConfigs.id JOIN enums ON enums.name = 'status' AND enums.value = runs.status").fetchall()
        (experiments,) = con.execute("SELECT COUNT(*) FROM experiments").fetchone()
    finally:
        con.close()
    assert experiments == 1 and len(got) == len(rows) == 3 * len(METHODS)
    expected = {(r["method"], int(r["map"][-3:]), r["seed"]): r for r in rows}
    assert {(name, m, s) for name, m, s, *_ in got} == set(expected)
    for name, m, s, t, solved, status, c_bot, length in got:
        row = expected[(name, m, s)]
        assert status == row["status"] == "feasible" and solved == 1
        assert t == pytest.approx(row["out"]["time_s"]) and c_bot == pytest.approx(row["out"]["c_bot_mbps"])
        assert length == pytest.approx(row["out"]["length_m"])


def test_warmstart_rows_are_keyed_by_their_time_limit_and_pipeline_options():
    import arm2air_opt as ao
    from studies import warmstart
    from studies._tasks import refine_options_to_dict

    maps = {"planning-test/000": ao.generate_city(*ao.split_specs("planning-test")[0], split="planning-test")}
    refine = refine_options_to_dict()

    def ids(time_limit, refine=refine):
        tasks, _ = warmstart._tasks(maps, ["scip", "highs"], {}, time_limit, refine)
        return {t.method: t.id for t in tasks}

    at_60 = ids(60.0)
    assert ids(60.0) == at_60 and set(at_60) == {"cold-micp/scip", "cold-micp/highs", "cold-nlp", "warm-coarse"}
    assert set(ids(5.0).values()).isdisjoint(at_60.values())
    other = refine_options_to_dict(ao.RefineOptions(quality_slack=0.1))
    assert set(ids(60.0, other).values()).isdisjoint(at_60.values())
