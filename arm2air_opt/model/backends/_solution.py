"""``CorridorSolution``, a backend's answer, and the helpers every backend builds it with."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...scene._result import Status
from .._corridor_model import CorridorProblem

__all__ = ["CorridorSolution", "decoded_solution", "longest_hop", "no_solution"]


@dataclass(frozen=True, eq=False)
class CorridorSolution:
    """A backend's answer. ``relays`` (N, 3) and ``assignment`` (N+1,) are None when it
    found no solution. ``objective`` is the longest hop (m) of the returned solution,
    recomputed from its points; ``bound`` a proven lower bound on the model's optimum."""

    backend: str
    form: str
    status: Status
    relays: np.ndarray | None
    assignment: np.ndarray | None
    objective: float | None
    bound: float | None
    nodes: int | None
    time_s: float
    message: str = ""
    stats: dict = field(default_factory=dict)

    @property
    def gap(self) -> float | None:
        if self.objective is None or self.bound is None or self.objective <= 0:
            return None
        return max(0.0, (self.objective - self.bound) / self.objective)

    def to_dict(self) -> dict:
        return {
            "backend": self.backend, "form": self.form, "status": self.status.value,
            "objective_m": self.objective, "bound_m": self.bound, "gap": self.gap, "nodes": self.nodes,
            "time_s": self.time_s, "message": self.message,
            "assignment": None if self.assignment is None else self.assignment.tolist(), **self.stats,
        }



def no_solution(backend, form, status, start, message, **stats) -> CorridorSolution:
    return CorridorSolution(backend, form, status, None, None, None, stats.pop("bound", None),
                            stats.pop("nodes", None), time.perf_counter() - start, message, stats)


def longest_hop(problem: CorridorProblem, relays: np.ndarray) -> float:
    chain = np.vstack([problem.gateway, relays, problem.target])
    return float(np.max(np.linalg.norm(np.diff(chain, axis=0), axis=1)))


def decoded_solution(problem, mip, backend, status, z, bound, nodes, start, message="", **stats) -> CorridorSolution:
    relays, assignment = mip.decode(z, problem.n_hops)
    return CorridorSolution(backend, mip.form, status, relays, assignment, longest_hop(problem, relays),
                            bound, nodes, time.perf_counter() - start, message, {**mip.info, **stats})

