"""One Result type and one Status enum for every method, with a JSON round trip."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import numpy as np

from ._errors import InputError
from ._metrics import Metrics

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
    none), status, verified metrics, per-stage timings (s) and solver statistics."""

    method: str
    status: Status
    chain: np.ndarray | None
    metrics: Metrics | None
    timings_s: dict[str, float] = field(default_factory=dict)
    solver: dict = field(default_factory=dict)
    message: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.status, Status):
            raise InputError("status", self.status, "must be a Status")
        if self.metrics is not None and self.status in (Status.OPTIMAL, Status.FEASIBLE) and not self.metrics.feasible:
            raise InputError("status", self.status.value, "a chain that fails the verifier cannot be reported feasible")
        if self.chain is not None:
            object.__setattr__(self, "chain", np.array(self.chain, dtype=float))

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
            "solver": self.solver,
            "message": self.message,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "Result":
        if not isinstance(data, dict):
            raise InputError("result", data, "must be a JSON object")
        missing = [k for k in ("method", "status", "chain", "metrics") if k not in data]
        if missing:
            raise InputError(f"result.{missing[0]}", None, "is missing")
        return cls(
            method=data["method"],
            status=Status.parse(data["status"]),
            chain=None if data["chain"] is None else np.array(data["chain"], dtype=float),
            metrics=None if data["metrics"] is None else Metrics.from_dict(data["metrics"]),
            timings_s=dict(data.get("timings_s", {})),
            solver=dict(data.get("solver", {})),
            message=data.get("message", ""),
        )

    def to_json(self, path: str | Path | None = None) -> str:
        """The JSON text; also written to ``path`` when given."""
        text = json.dumps(self.to_dict(), indent=2, default=_json_default)
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            Path(path).write_text(text + "\n", encoding="utf-8")
        return text

    @classmethod
    def from_json(cls, text: str) -> "Result":
        return cls.from_dict(json.loads(text))

    @classmethod
    def load(cls, path: str | Path) -> "Result":
        return cls.from_json(Path(path).read_text(encoding="utf-8"))


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")
