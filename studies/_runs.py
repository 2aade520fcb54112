"""What every study shares: a run folder with its resolved config and environment, and a
results table written row by row so that an interrupted study resumes where it stopped."""

from __future__ import annotations

import csv
import datetime as _dt
import json
import platform
import socket
import sys
from importlib import metadata
from pathlib import Path

_PACKAGES = ("numpy", "scipy", "matplotlib", "casadi", "drake", "cvxpy", "clarabel", "torch",
             "pytorch-kinematics", "trimesh", "ompl")


def package_versions() -> dict[str, str]:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def write_run_info(out_dir: Path, study: str, config: dict) -> Path:
    """``run.json`` beside the results: config, versions, host, date, command line."""
    out_dir.mkdir(parents=True, exist_ok=True)
    info = {
        "study": study,
        "config": config,
        "command": sys.argv,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "host": socket.gethostname(),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "packages": package_versions(),
    }
    path = out_dir / "run.json"
    path.write_text(json.dumps(info, indent=2, default=str) + "\n", encoding="utf-8")
    return path


class ResultsTable:
    """A CSV file of result rows keyed by ``key_fields``; each row is flushed when added.

    Opening an existing file with the same columns resumes it: :meth:`has` tells which
    keys are done. A file with other columns is an error (delete it or choose another).
    """

    def __init__(self, path: Path, fields: list[str], key_fields: list[str]):
        self.path = Path(path)
        self.fields = list(fields)
        self.key_fields = list(key_fields)
        self.rows: list[dict] = []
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
