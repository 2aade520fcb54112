"""Small converters used by every ``__post_init__``: they turn user input into canonical
numpy values or raise :class:`ScenarioError` naming the field."""

from __future__ import annotations

import json
import math
from dataclasses import fields
from numbers import Integral, Real
from pathlib import Path

import numpy as np

from ._errors import InputError, ScenarioError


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


def positive(value: object, field: str) -> float:
    out = real(value, field)
    if out <= 0.0:
        raise ScenarioError(field, value, "must be > 0")
    return out


def non_negative(value: object, field: str) -> float:
    out = real(value, field)
    if out < 0.0:
        raise ScenarioError(field, value, "must be >= 0")
    return out


def integer(value: object, field: str, minimum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ScenarioError(field, value, "must be an integer")
    out = int(value)
    if minimum is not None and out < minimum:
        raise ScenarioError(field, value, f"must be >= {minimum}")
    return out


def array(value: object, field: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A finite float64 array of the given shape (``None`` = any length), read-only."""
    _require_numeric_leaves(value, field)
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
    out.setflags(write=False)
    return out


def vec3(value: object, field: str) -> np.ndarray:
    return array(value, field, (3,))


def text(value: object, field: str) -> str:
    if not isinstance(value, str):
        raise ScenarioError(field, value, "must be a string")
    return value


def _require_numeric_leaves(value: object, field: str) -> None:
    """Every leaf must be a real number: numpy would silently accept ``True`` or ``"2"``."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise ScenarioError(field, value, "must contain only numbers")
        return
    if isinstance(value, (list, tuple)):
        for item in value:
            _require_numeric_leaves(item, field)
    elif isinstance(value, bool) or not isinstance(value, Real):
        raise ScenarioError(field, value, "must contain only numbers")


def _fmt(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


def read_json(path: str | Path, error: type[InputError] = ScenarioError) -> object:
    """The parsed content of a JSON file; text that is not JSON raises ``error`` on "file"."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8", errors="replace"))
    except json.JSONDecodeError as err:
        raise error("file", str(path), f"is not valid JSON ({err.msg} at line {err.lineno})") from None


def dataclass_eq(self, other: object) -> bool:
    """``__eq__`` for frozen dataclasses holding numpy arrays: field by field, arrays exactly."""
    if type(other) is not type(self):
        return NotImplemented
    return all(_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))


def _equal(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and np.array_equal(a, b)
    return bool(a == b)
