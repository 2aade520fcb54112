"""Small converters used by every ``__post_init__``: they turn user input into canonical
numpy values or raise :class:`ScenarioError` naming the field."""

from __future__ import annotations

import json
import math
from dataclasses import fields
from itertools import chain
from numbers import Integral, Real
from pathlib import Path

import numpy as np

from ._errors import InputError, ScenarioError

__all__ = ["real", "positive", "non_negative", "integer", "array", "vec3", "text", "numeric_leaves",
           "read_json", "check_time_limit", "dataclass_eq"]


def real(value: object, field: str) -> float:
    """A finite real number (bool is rejected: ``True`` is not a distance)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ScenarioError(field, value, "must be a number")
    try:
        out = float(value)
    except OverflowError:
        raise ScenarioError(field, value, "must be finite") from None
    if not math.isfinite(out):
        raise ScenarioError(field, value, "must be finite")
    return out


def _at_most(out: float, value: object, field: str, maximum: float | None) -> float:
    if maximum is not None and out > maximum:
        raise ScenarioError(field, value, f"must be <= {maximum:g}")
    return out


def positive(value: object, field: str, maximum: float | None = None) -> float:
    out = real(value, field)
    if out <= 0.0:
        raise ScenarioError(field, value, "must be > 0")
    return _at_most(out, value, field, maximum)


def non_negative(value: object, field: str, maximum: float | None = None) -> float:
    out = real(value, field)
    if out < 0.0:
        raise ScenarioError(field, value, "must be >= 0")
    return _at_most(out, value, field, maximum)


def integer(value: object, field: str, minimum: int | None = None, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ScenarioError(field, value, "must be an integer")
    out = int(value)
    if minimum is not None and out < minimum:
        raise ScenarioError(field, value, f"must be >= {minimum}")
    if maximum is not None and out > maximum:
        raise ScenarioError(field, value, f"must be <= {maximum:,}")
    return out


def array(value: object, field: str, shape: tuple[int | None, ...], bound: float | None = None) -> np.ndarray:
    """A finite float64 array of the given shape (``None`` = any length), read-only;
    with ``bound``, every entry must lie in [-bound, bound]."""
    numeric_leaves(value, field)
    try:
        out = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ScenarioError(field, value, f"must be finite numbers of shape {_fmt(shape)}") from None
    if out.dtype == object or out.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(out.shape, shape)
    ):
        raise ScenarioError(field, value, f"must have shape {_fmt(shape)}")
    if not np.all(np.isfinite(out)):
        raise ScenarioError(field, value, "must be finite")
    if bound is not None and out.size and float(np.max(np.abs(out))) > bound:
        raise ScenarioError(field, value, f"must lie within +-{bound:g}")
    out.setflags(write=False)
    return out


def vec3(value: object, field: str, bound: float | None = None) -> np.ndarray:
    return array(value, field, (3,), bound)


def text(value: object, field: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(field, value, "must be a string")
    return value


def numeric_leaves(value: object, field: str, error: type[InputError] = ScenarioError) -> None:
    """Every leaf must be a real number: numpy would silently accept ``True`` or ``"2"``.
    Walked with a stack, not recursion, so that deep nesting cannot overflow it; each list
    is walked once, so that a list holding itself ends the walk too."""
    if _plain_rows(value):
        return
    stack, seen = [value], set()
    while stack:
        item = stack.pop()
        if isinstance(item, np.ndarray):
            if item.dtype.kind not in "iuf":
                raise error(field, value, "must contain only numbers")
        elif isinstance(item, (list, tuple)):
            if id(item) not in seen:
                seen.add(id(item))
                stack.extend(item)
        elif isinstance(item, bool) or not isinstance(item, Real):
            if hasattr(item, "__array__") and np.asarray(item).dtype.kind in "iuf":
                continue  # another library's numeric array (a tensor, an xarray)
            raise error(field, value, "must contain only numbers")


_PLAIN = frozenset((int, float))


def _plain_rows(value: object) -> bool:
    """A list of lists of plain ints and floats (vertices as JSON gives them), checked at C
    speed: the walk below costs about 1 us a number, most of a big city's import."""
    if not isinstance(value, list) or not all(type(row) is list for row in value):
        return False
    return set(map(type, chain.from_iterable(value))) <= _PLAIN


def _fmt(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


def read_json(path: str | Path, error: type[InputError] = ScenarioError) -> object:
    """The parsed content of a JSON file. A file that cannot be read, or text that is not
    JSON (or nests deeper than the parser can follow), raises ``error`` on "file"."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise error("file", str(path), "does not exist") from None
    except IsADirectoryError:
        raise error("file", str(path), "is a folder, not a file") from None
    except OSError as err:
        raise error("file", str(path), f"cannot be read ({err.strerror or err})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise error("file", str(path), f"is not valid JSON ({err.msg} at line {err.lineno})") from None
    except RecursionError:
        raise error("file", str(path), "nests arrays or objects too deeply to read") from None
    except ValueError as err:  # e.g. an integer longer than Python's digit limit
        raise error("file", str(path), f"is not valid JSON ({err})") from None


def check_time_limit(value: object, field: str = "time_limit") -> float:
    """A time limit in seconds: a finite number > 0 (``True`` is not a duration)."""
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InputError(field, value, "must be a positive number of seconds")
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not (math.isfinite(out) and out > 0.0):
        raise InputError(field, value, "must be a finite positive number of seconds")
    return out


def dataclass_eq(self, other: object) -> bool:
    """``__eq__`` for frozen dataclasses holding numpy arrays: field by field, arrays exactly."""
    if type(other) is not type(self):
        return NotImplemented
    return all(_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))


def _equal(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    return bool(a == b)
