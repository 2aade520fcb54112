"""What every study shares: the task runner, its results store and run folder, and the
tables and figures of the results.

A study is a list of :class:`Task` objects: (study, map, method, seed) with plain-data
inputs (``options`` that shape the row, per-task ``data`` such as the scenario as
``ao.scenario_to_dict`` gives it) and the name of a function ``"module:function"`` that a
worker imports and calls with the task's dictionary, building its solvers there (CasADi,
Drake and torch objects never travel). :func:`run_tasks` runs the tasks that its folder does
not hold yet, on the executor asked for (in this process, local worker processes, or Ray;
see ``studies._executors``), and writes one row per task into the folder's store
(``rows.jsonl``, see ``studies._store``) as each ends: a rerun of a killed study resumes
where it stopped. A task is keyed by a hash of everything it is made of (its function,
options, budget and data, and the code that computes it: ``code_digest``), so a rerun with
other options, or after a change to the code, computes new rows and leaves the old ones in
the store untouched. A task that raises, crashes its worker or runs past its
budget is a row with status ``failed`` or ``timeout`` and its ``error``.

    tasks = [Task("mystudy", name, "arm2air", "studies._tasks:solve_task",
                  options={"method": "arm2air", "time_limit": 30.0},
                  data={"scenario": ao.scenario_to_dict(scn)}, budget_s=90.0) for name, scn in maps]
    rows = run_tasks(tasks, "runs/mystudy", workers=2)       # one row per task, in task order
"""

from __future__ import annotations

import collections
import csv
import datetime as _dt
import functools
import hashlib
import importlib.util
import json
import os
import platform
import socket
import sys
import time
from dataclasses import dataclass, field
from functools import cached_property
from importlib import metadata
from pathlib import Path
from typing import Callable, Iterable

from ._executors import EXECUTORS, make_executor
from ._store import Store, canonical_json, digest, write_atomic, write_csv

__all__ = ["RUNNER_FAILURES", "ResultsTable", "Task", "add_runner_arguments", "code_digest", "format_table",
           "package_versions", "parse_counts", "parse_numbers", "plot_vs_paper", "read_run_info", "run_tasks", "runner_options",
           "write_csv", "write_run_info"]

RUNNER_FAILURES = ("failed", "timeout")        # statuses of tasks that gave no output
# The packages whose files compute a row (source, shipped checkpoint and data).
_CODE_PACKAGES = ("arm2air_opt", "arm2air_learn", "baselines", "studies")
_PACKAGES = ("numpy", "scipy", "matplotlib", "casadi", "drake", "cvxpy", "clarabel", "torch",
             "pytorch-kinematics", "trimesh", "ompl", "ray", "tqdm")


def package_versions() -> dict[str, str]:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def read_run_info(out_dir: Path) -> dict:
    """``run.json`` of a run folder ({} when there is none or it is unreadable)."""
    try:
        info = json.loads((Path(out_dir) / "run.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


def write_run_info(out_dir: Path, study: str, config: dict) -> Path:
    """``run.json`` beside the results: config, versions, host, date, command line. The
    runs before it in the same folder are kept, shortened, under ``previous``; the tasks of
    this run are added by :func:`run_tasks`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    old = read_run_info(out_dir)
    previous = old.pop("previous", []) if old else []
    if old:
        tasks = old.get("tasks", {})
        previous.append({k: old.get(k) for k in ("study", "date", "command", "config")}
                        | {"options_keys": sorted(tasks.get("options", {}))})
    info = {
        "study": study,
        "config": config,
        "command": sys.argv,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "host": socket.gethostname(),
        "date": _now(),
        "packages": package_versions(),
        "previous": previous,
    }
    path = out_dir / "run.json"
    write_atomic(path, json.dumps(info, indent=2, default=str) + "\n")
    return path


def _record_tasks(out_dir: Path, tasks: list["Task"], executor: str, elapsed_s: float) -> None:
    """Add ``tasks`` (ids, and the options of each options key) to this run's ``run.json``."""
    info = read_run_info(out_dir) or {"study": tasks[0].study if tasks else "", "date": _now(), "command": sys.argv}
    rec = info.setdefault("tasks", {"count": 0, "ids": [], "options": {}, "executors": []})
    ids = dict.fromkeys(rec.get("ids", []))
    ids.update(dict.fromkeys(t.id for t in tasks))
    rec["ids"] = list(ids)
    rec["count"] = len(ids)
    for t in tasks:
        rec.setdefault("options", {})[t.options_key] = {"method": t.method, "fn": t.fn, "options": t.options,
                                                         "budget_s": t.budget_s}
    rec["executors"] = sorted(set(rec.get("executors", [])) | {executor})
    rec["elapsed_s"] = round(rec.get("elapsed_s", 0.0) + elapsed_s, 3)
    rec["finished"] = _now()
    write_atomic(Path(out_dir) / "run.json", json.dumps(info, indent=2, default=str) + "\n")


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """A hash of every file of the packages that compute rows (their source, the shipped
    checkpoint and data; caches left out), once per process. Part of every task's key, so
    that a row is reused only by the code that made it: a rerun into an old folder after a
    change to the code computes its rows anew, where it would have mixed in old ones."""
    h = hashlib.sha256()
    for package in _CODE_PACKAGES:
        spec = importlib.util.find_spec(package)
        if spec is None or not spec.submodule_search_locations:
            continue
        root = Path(list(spec.submodule_search_locations)[0])
        for path in sorted(root.rglob("*")):
            if path.is_file() and "__pycache__" not in path.parts and path.suffix != ".pyc":
                h.update(f"{package}/{path.relative_to(root).as_posix()}\0".encode())
                h.update(path.read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One unit of a study. ``fn`` is ``"module:function"``, called in the worker as
    ``fn(task_dict) -> dict`` of plain data (the row's ``out``); ``options`` (settings that
    shape the row) and ``data`` (per-task inputs) must be JSON data; ``budget_s`` bounds the
    task's wall time (None: unbounded)."""

    study: str
    map: str
    method: str
    fn: str
    seed: int = 0
    options: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)
    budget_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("study", "map", "method"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"{name}: {getattr(self, name)!r} must be a non-empty string")
        module, _, attr = self.fn.partition(":") if isinstance(self.fn, str) else ("", "", "")
        if not module or not attr:
            raise ValueError(f"fn: {self.fn!r} must name a function as 'module:function'")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"seed: {self.seed!r} must be an integer")
        if self.budget_s is not None and not (isinstance(self.budget_s, (int, float)) and self.budget_s > 0):
            raise ValueError(f"budget_s: {self.budget_s!r} must be a positive number of seconds or None")
        for name in ("options", "data"):
            value = getattr(self, name)
            if not isinstance(value, dict):
                raise ValueError(f"{name}: must be a dict, got {type(value).__name__}")
            try:
                canonical_json(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name}: must be JSON data ({exc})") from None

    @cached_property
    def options_key(self) -> str:
        """The hash of what shapes the row apart from its data: function, options, budget."""
        return digest({"fn": self.fn, "options": self.options, "budget_s": self.budget_s})

    @cached_property
    def id(self) -> str:
        return digest({"study": self.study, "map": self.map, "method": self.method, "seed": self.seed,
                       "options_key": self.options_key, "data": digest(self.data, 64), "code": code_digest()}, 24)

    def to_dict(self) -> dict:
        return {"id": self.id, "study": self.study, "map": self.map, "method": self.method, "seed": self.seed,
                "fn": self.fn, "options": self.options, "data": self.data, "budget_s": self.budget_s,
                "options_key": self.options_key}


def _row(task: dict, outcome: dict, executor: str) -> dict:
    out = outcome.get("out")
    if outcome["outcome"] == "ok":
        status = out.get("status") if isinstance(out.get("status"), str) else "done"
    else:
        status = outcome["outcome"]
    return {"id": task["id"], "study": task["study"], "map": task["map"], "method": task["method"],
            "seed": task["seed"], "options_key": task["options_key"], "status": status,
            "error": outcome.get("error", ""), "wall_s": round(float(outcome.get("wall_s") or 0.0), 4),
            "host": outcome.get("host", ""), "pid": outcome.get("pid"), "executor": executor,
            "finished": _now(), "out": out}


def run_tasks(tasks: Iterable[Task], out_dir: Path, *, executor: str = "auto", workers: int | None = None,
              address: str | None = None, follow: Callable[[dict], Iterable[Task]] | None = None,
              retry_failed: bool = False, progress: bool = True) -> list[dict]:
    """Run every task whose row ``out_dir`` does not hold yet; return the rows of all of
    them, in task order (each task's follow-ups right after it).

    ``follow(row)`` may return further tasks that depend on a row (it is called for every
    row of these tasks, old or new, so a resumed run finds its follow-ups again). With
    ``retry_failed``, tasks whose row is ``failed`` or ``timeout`` run again. ``executor``,
    ``workers``, ``address``: see ``studies._executors.make_executor``. The progress bar
    goes to stderr when it is a terminal.
    """
    from tqdm import tqdm

    out_dir = Path(out_dir)
    tasks = list(tasks)
    order: dict[str, Task] = {}
    children: dict[str | None, list[str]] = {None: []}       # a task's follow-ups come right after it
    queue: collections.deque = collections.deque()
    t0 = time.perf_counter()
    with Store(out_dir) as store, tqdm(total=0, desc=tasks[0].study if tasks else "", unit="task", file=sys.stderr,
                                       disable=None if progress else True, dynamic_ncols=True) as bar:
        if store.dropped:
            print(f"note: {store.path}: dropped {store.dropped} torn or unreadable row(s); their tasks run again",
                  file=sys.stderr)

        def admit(new: Iterable[Task], parent: str | None = None) -> None:
            for task in new:
                if not isinstance(task, Task):
                    raise TypeError(f"a task must be a Task, got {type(task).__name__}")
                if task.id in order:
                    continue
                order[task.id] = task
                children[parent].append(task.id)
                children[task.id] = []
                row = store.get(task.id)
                if row is not None and not (retry_failed and row["status"] in RUNNER_FAILURES):
                    if follow is not None:
                        admit(follow(row), task.id)
                    continue
                queue.append(task.to_dict())
                bar.total += 1
                bar.refresh()

        admit(tasks)
        if queue:
            ex = make_executor(executor, workers, pending=len(queue), address=address,
                               log_path=out_dir / "workers.log")

            def done(task: dict, outcome: dict) -> None:
                row = _row(task, outcome, ex.name)
                store.add(row)
                bar.update(1)
                bar.set_postfix_str(f"{row['map']} {row['method']}: {row['status']}", refresh=False)
                if follow is not None:
                    admit(follow(row), row["id"])

            with ex:
                ex.run(queue, done)
            name = ex.name
        else:
            name = "none"
        rows = [store.get(i) for i in _tree_order(children)]
    _record_tasks(out_dir, list(order.values()), name, time.perf_counter() - t0)
    failed = [r for r in rows if r["status"] in RUNNER_FAILURES and r["error"]]
    if failed:
        print(f"note: {len(failed)} of {len(rows)} tasks gave no result (first: {failed[0]['map']} "
              f"{failed[0]['method']}: {failed[0]['status']}: {failed[0]['error']})", file=sys.stderr)
    return rows


def _tree_order(children: dict) -> list[str]:
    out, stack = [], list(reversed(children[None]))
    while stack:
        node = stack.pop()
        out.append(node)
        stack.extend(reversed(children[node]))
    return out


def parse_numbers(text: str, flag: str) -> list[float]:
    """A comma-separated list of numbers from the command line; a one-line exit otherwise."""
    try:
        return [float(s) for s in text.split(",") if s]
    except ValueError:
        raise SystemExit(f"error: {flag}: {text!r} must be comma-separated numbers") from None


def parse_counts(text: str, flag: str, least: int = 0) -> list[int]:
    """A comma-separated list of integers of at least ``least`` ('' for none); a one-line exit
    otherwise, naming the flag and the item."""
    counts = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if not item.isdigit() or int(item) < least:
            raise SystemExit(f"error: {flag}: {item!r} must be an integer of at least {least}")
        counts.append(int(item))
    return counts


def add_runner_arguments(parser) -> None:
    """The runner's command-line options: --workers, --executor, --address, --retry-failed."""
    g = parser.add_argument_group("runner")
    g.add_argument("--workers", type=int, default=None,
                   help="parallel workers (default: one per CPU; 1 runs the tasks in this process)")
    g.add_argument("--executor", choices=EXECUTORS, default="auto",
                   help="inline (this process), local (worker processes), ray; auto: local for more than a "
                        "few tasks, ray when --address is given (default %(default)s)")
    g.add_argument("--address", default=None, help="Ray cluster HOST:PORT (implies --executor ray)")
    g.add_argument("--retry-failed", action="store_true", help="run again the tasks that failed or timed out")


def runner_options(args) -> dict:
    """The :func:`run_tasks` keywords from parsed :func:`add_runner_arguments` options."""
    if args.workers is not None and args.workers < 1:
        raise SystemExit(f"error: --workers: {args.workers} must be at least 1")
    executor = "ray" if args.address and args.executor == "auto" else args.executor
    return {"executor": executor, "workers": args.workers, "address": args.address, "retry_failed": args.retry_failed}


class ResultsTable:
    """A CSV file of result rows keyed by ``key_fields``; each row is flushed when added.

    Opening an existing file with the same columns resumes it: :meth:`has` tells which
    keys are done; a torn last line (a run killed while writing it) is cut off. A file with
    other columns is an error (delete it or choose another). The task runner's store
    (:func:`run_tasks`) supersedes this table; the training studies still use it.
    """

    def __init__(self, path: Path, fields: list[str], key_fields: list[str]):
        self.path = Path(path)
        self.fields = list(fields)
        self.key_fields = list(key_fields)
        self.rows: list[dict] = []
        if self.path.exists() and self.path.stat().st_size > 0:
            data = self.path.read_bytes()
            if not data.endswith(b"\n"):
                with open(self.path, "r+b") as f:
                    f.truncate(data.rfind(b"\n") + 1)
        if self.path.exists() and self.path.stat().st_size > 0:
            with self.path.open(newline="", encoding="utf-8") as f:
                reader = csv.DictReader(f)
                if reader.fieldnames != self.fields:
                    raise ValueError(
                        f"{self.path}: its columns {reader.fieldnames} differ from this study's; "
                        "remove it or pass another --out"
                    )
                self.rows = list(reader)
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("w", newline="", encoding="utf-8") as f:
                csv.DictWriter(f, self.fields).writeheader()
        self._done = {self._key(r) for r in self.rows}

    def _key(self, row: dict) -> tuple:
        return tuple(str(row[k]) for k in self.key_fields)

    def has(self, **key) -> bool:
        return self._key(key) in self._done

    def add(self, row: dict) -> None:
        missing = [k for k in self.fields if k not in row]
        if missing:
            raise KeyError(f"row lacks {missing}")
        clean = {k: row[k] for k in self.fields}
        with self.path.open("a", newline="", encoding="utf-8") as f:
            csv.DictWriter(f, self.fields).writerow(clean)
            f.flush()
            os.fsync(f.fileno())
        self.rows.append({k: str(v) for k, v in clean.items()})
        self._done.add(self._key(clean))


def format_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Plain-text table; ``columns`` are (field, header, format spec)."""
    cells = [[header for _, header, _ in columns]]
    for row in rows:
        cells.append([format(row[f], spec) if spec else str(row[f]) for f, _, spec in columns])
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def plot_vs_paper(labels: list[str], ours: list, paper: list[tuple[float, float]], path: Path, *,
                  ylabel: str, title: str = "") -> None:
    """Bars of this run's mean +- std (one array of values per label) beside the paper's."""
    from matplotlib.figure import Figure

    import numpy as np

    fig = Figure(figsize=(max(5.0, 1.1 * len(labels) + 1.5), 3.4), layout="constrained")
    ax = fig.add_subplot()
    xs = np.arange(len(labels))
    values = [np.asarray(v, dtype=float) for v in ours]
    ax.bar(xs - 0.2, [v.mean() for v in values], 0.4, yerr=[v.std(ddof=1) if len(v) > 1 else 0.0 for v in values],
           capsize=3, label="this run")
    ax.bar(xs + 0.2, [m for m, _ in paper], 0.4, yerr=[s for _, s in paper], capsize=3, label="paper")
    ax.set_xticks(xs, labels, rotation=20 if len(labels) > 3 else 0, ha="right" if len(labels) > 3 else "center")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend()
    fig.savefig(path, dpi=120)
