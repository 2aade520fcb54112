"""One Result type and one Status enum for every method, with a JSON round trip.

The files are standard JSON (RFC 8259), which has no infinite or NaN numbers: a non-finite
float anywhere in a Result is written as the string ``"inf"``, ``"-inf"`` or ``"nan"``, and
the reader turns exactly these strings in the solver statistics back into floats. numpy
scalars and arrays are written as numbers and lists (and read back as such).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from enum import Enum
from pathlib import Path

import numpy as np

from .._errors import InputError
from .._validate import numeric_leaves, read_json
from ._metrics import Metrics
from ._record import SolveRecord

__all__ = ["Status", "Result"]


class Status(Enum):
    """Outcome of a method. Backends map their own codes onto these, one table per backend."""

    OPTIMAL = "optimal"          # feasible and proven optimal for the method's model
    FEASIBLE = "feasible"        # passes the exact verifier, optimality not proven
    INFEASIBLE = "infeasible"    # no feasible chain exists / was found, and the method says so
    TIMEOUT = "timeout"          # the time limit ended the method
    FAILED = "failed"            # the method or its backend failed

    @classmethod
    def parse(cls, text: str) -> "Status":
        try:
            return cls(text.lower())
        except (ValueError, AttributeError):
            raise InputError("status", text, f"must be one of {[s.value for s in cls]}") from None


@dataclass(frozen=True, eq=False)
class Result:
    """A method's output: its chain (N+2, 3, endpoints included, or None when it produced
    none), status, verified metrics, per-stage timings (s) and the record of what the
    solve did (``SolveRecord``)."""

    method: str
    status: Status
    chain: np.ndarray | None
    metrics: Metrics | None
    timings_s: dict[str, float] = field(default_factory=dict)
    solver: SolveRecord = field(default_factory=SolveRecord)    # a dict is read as its JSON form
    message: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.status, Status):
            raise InputError("status", self.status, "must be a Status")
        if self.metrics is not None and self.status in (Status.OPTIMAL, Status.FEASIBLE) and not self.metrics.feasible:
            raise InputError("status", self.status.value, "a chain that fails the verifier cannot be reported feasible")
        if self.chain is not None:
            object.__setattr__(self, "chain", np.array(self.chain, dtype=float))
        if isinstance(self.solver, dict):
            object.__setattr__(self, "solver", SolveRecord.from_dict(self.solver))
        elif not isinstance(self.solver, SolveRecord):
            raise InputError("solver", type(self.solver).__name__, "must be a SolveRecord or its JSON form (a dict)")

    @property
    def feasible(self) -> bool:
        return self.metrics is not None and self.metrics.feasible

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "status": self.status.value,
            "chain": None if self.chain is None else self.chain.tolist(),
            "metrics": None if self.metrics is None else self.metrics.to_dict(),
            "timings_s": dict(self.timings_s),
            "solver": self.solver.to_dict(),
            "message": self.message,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Result":
        """A Result from its JSON object; anything malformed raises :class:`InputError`
        naming the key (``result.chain``, ``result.metrics``, ...)."""
        if not isinstance(data, dict):
            raise InputError("result", data, "must be a JSON object")
        missing = [k for k in ("method", "status", "chain", "metrics") if k not in data]
        if missing:
            raise InputError(f"result.{missing[0]}", None, "is missing")
        for key, kind in (("method", str), ("message", str), ("timings_s", dict), ("solver", dict)):
            if key in data and not isinstance(data[key], kind):
                raise InputError(f"result.{key}", data[key], f"must be a JSON {_KIND[kind]}")
        _shallow(data.get("solver", {}), "result.solver")
        timings = data.get("timings_s", {})
        for stage, seconds in timings.items():
            if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds):
                raise InputError(f"result.timings_s.{stage}", seconds, "must be a finite number of seconds")
        return cls(
            method=data["method"],
            status=Status.parse(data["status"]),
            chain=None if data["chain"] is None else _chain(data["chain"]),
            metrics=None if data["metrics"] is None else _metrics(data["metrics"]),
            timings_s=dict(timings),
            solver=_restore_floats(dict(data.get("solver", {}))),
            message=data.get("message", ""),
        )

    def to_json(self, path: str | Path | None = None) -> str:
        """The JSON text (standard JSON: non-finite floats as ``"inf"``, ``"-inf"``, ``"nan"``,
        see the module docstring); also written to ``path`` when given."""
        text = json.dumps(_plain(self.to_dict()), indent=2, allow_nan=False)
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(text + "\n", encoding="utf-8")
        return text

    @classmethod
    def from_json(cls, text: str) -> "Result":
        """The Result of a JSON text (what :meth:`to_json` writes); malformed text raises
        :class:`InputError` naming the key."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise InputError("result", text, f"is not valid JSON ({err.msg} at line {err.lineno})") from None
        except RecursionError:
            raise InputError("result", text, "nests arrays or objects too deeply to read") from None
        except ValueError as err:  # e.g. an integer longer than Python's digit limit
            raise InputError("result", text, f"is not valid JSON ({err})") from None
        return cls.from_dict(data)

    @classmethod
    def load(cls, path: str | Path) -> "Result":
        """Read a Result file; a missing, unreadable or malformed file raises :class:`InputError`."""
        return cls.from_dict(read_json(path, InputError))


_KIND = {str: "string", dict: "object"}


def _chain(value, where: str = "result.chain") -> np.ndarray:
    numeric_leaves(value, where, InputError)
    try:
        chain = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(where, value, "must be a list of finite [x, y, z] points") from None
    if chain.ndim != 2 or chain.shape[1] != 3 or len(chain) < 2:
        raise InputError(where, value, "must be a list of at least 2 [x, y, z] points")
    if not np.all(np.isfinite(chain)):
        raise InputError(where, value, "must be finite")
    return chain


_MAX_SOLVER_DEPTH = 32  # solver statistics nest a few levels; to_json must be able to write them back


def _shallow(value, where: str) -> None:
    """Refuse nesting deeper than ``_MAX_SOLVER_DEPTH`` (walked with a stack, not recursion)."""
    stack = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if depth > _MAX_SOLVER_DEPTH:
            raise InputError(where, value, f"nests deeper than {_MAX_SOLVER_DEPTH} levels")
        if isinstance(item, dict):
            stack.extend((v, depth + 1) for v in item.values())
        elif isinstance(item, list):
            stack.extend((v, depth + 1) for v in item)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and abs(x) <= _FLOAT_MAX


def _is_index(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


_FLOAT_MAX = float(np.finfo(float).max)
# What each Metrics field holds in a file, with N from its chain (N+2 points): the reader
# checks this before Metrics.from_dict, which converts values without checking them.
_METRIC_KINDS = {
    "hop_dist_m": "hop numbers", "hop_capacity_bps": "hop numbers",
    "hop_los": "hop flags", "hop_in_range": "hop flags", "hop_rate_ok": "hop flags",
    "relay_altitude_ok": "relay flags", "relay_in_workspace": "relay flags",
    "hop_blockers": "hop index lists", "separation_violations": "index pairs",
    "endpoints_ok": "flag", "feasible": "flag", "move_m": "number or null",
}


def _metrics(value) -> Metrics:
    if not isinstance(value, dict):
        raise InputError("result.metrics", value, "must be a JSON object or null")
    for f in fields(Metrics):
        if f.name not in value:
            raise InputError(f"result.metrics.{f.name}", None, "is missing")
    n = len(_chain(value["chain"], "result.metrics.chain")) - 2
    for f in fields(Metrics):
        if f.name != "chain":
            _check_metric(value[f.name], f"result.metrics.{f.name}", _METRIC_KINDS.get(f.name, "number"), n)
    try:
        return Metrics.from_dict(value)
    except (TypeError, ValueError, OverflowError) as err:  # a safety net: the checks above should catch it
        raise InputError("result.metrics", value, f"is malformed ({err})") from None


def _check_metric(v, where: str, kind: str, n: int) -> None:
    length = {"hop": n + 1, "relay": n}.get(kind.split()[0])
    if kind in ("hop numbers", "hop flags", "relay flags", "hop index lists"):
        item = {"numbers": _is_number, "flags": lambda x: isinstance(x, bool),
                "lists": lambda x: isinstance(x, list) and all(_is_index(i) for i in x)}[kind.split()[-1]]
        if not isinstance(v, list) or len(v) != length or not all(item(x) for x in v):
            raise InputError(where, v, f"must be a list of {length} {kind.split(' ', 1)[1]}")
    elif kind == "index pairs":
        if not isinstance(v, list) or not all(
            isinstance(p, list) and len(p) == 2 and all(_is_index(i) and i <= n + 1 for i in p) for p in v
        ):
            raise InputError(where, v, f"must be a list of [i, j] node pairs, 0 <= i, j <= {n + 1}")
    elif kind == "flag":
        if not isinstance(v, bool):
            raise InputError(where, v, "must be true or false")
    elif not (_is_number(v) or (kind == "number or null" and v is None)):
        raise InputError(where, v, f"must be a {kind}")


_NON_FINITE = {"inf": float("inf"), "-inf": float("-inf"), "nan": float("nan")}


def _plain(value):
    """``value`` with only JSON types: numpy scalars and arrays as Python numbers and lists,
    tuples as lists, non-finite floats as "inf", "-inf", "nan". Walked with a stack, so that
    deep statistics cannot exhaust the recursion limit."""
    def convert(x):
        if isinstance(x, np.ndarray):
            x = x.tolist()
        elif isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float) and not np.isfinite(x):
            return "nan" if np.isnan(x) else "inf" if x > 0 else "-inf"
        if isinstance(x, dict):  # copies, so that the Result's own statistics stay as they are
            return {(k.item() if isinstance(k, np.generic) else k): v for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return list(x)
        if x is None or isinstance(x, (bool, int, float, str)):
            return x
        raise TypeError(f"cannot write {type(x).__name__} to JSON")

    root = [value]
    stack = [root]
    while stack:
        node = stack.pop()
        for key in (list(node) if isinstance(node, dict) else range(len(node))):
            child = node[key] = convert(node[key])
            if isinstance(child, (dict, list)):
                stack.append(child)
    return root[0]


def _restore_floats(value):
    """The solver statistics as written: the strings "inf", "-inf", "nan" back to floats."""
    root = [value]
    stack = [root]
    while stack:
        node = stack.pop()
        for key in (node.keys() if isinstance(node, dict) else range(len(node))):
            child = node[key]
            if isinstance(child, str) and child in _NON_FINITE:
                node[key] = _NON_FINITE[child]
            elif isinstance(child, dict):
                node[key] = dict(child)
                stack.append(node[key])
            elif isinstance(child, list):
                node[key] = list(child)
                stack.append(node[key])
    return root[0]
