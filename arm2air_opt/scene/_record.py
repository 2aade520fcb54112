"""``SolveRecord``: what a solve did, as typed fields documented once.

Every field is ``None`` until a stage sets it, so a record says only what ran. The JSON form
(``to_dict``/``from_dict``) is flat, one key a field, with ``gate`` and the bounds' keys as
they have always been written, so files written before the record existed still load; a key
the record does not know (or a known key holding a value of the wrong type) is kept in
``method_stats`` and written back as it came.

``record["key"]`` and ``record.get("key")`` read the JSON form by its keys; they are kept
for one release for code written against the former dict and warn (``DeprecationWarning``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, fields

import numpy as np

__all__ = ["BOUND_MODELS", "BoundsRecord", "GateRecord", "SolveRecord"]

# The problem each lower bound on the longest hop holds for: "verifier" (every chain the exact
# verifier accepts) or "corridor" (the corridor model's chains, each hop in one free region).
BOUND_MODELS = {"straight_line": "verifier", "detour": "verifier", "region_graph": "corridor",
                "relaxation": "corridor"}


@dataclass
class GateRecord:
    """The quality gate's decision for the returned chain."""

    passed_by: str | None               # the bound that let it skip the topology search (None: none)
    learned_estimate_m: float | None    # the warm start's estimate of the optimum's longest hop
    gap_to_learned_estimate: float | None   # its longest hop over that estimate, minus 1

    def to_dict(self) -> dict:
        return {"passed_by": self.passed_by, "learned_estimate_m": self.learned_estimate_m,
                "gap_to_learned_estimate": self.gap_to_learned_estimate}

    @classmethod
    def parse(cls, value) -> GateRecord | None:
        keys = {"passed_by", "learned_estimate_m", "gap_to_learned_estimate"}
        if not (isinstance(value, dict) and set(value) == keys):
            return None
        if not (_is(value["passed_by"], str) and _is(value["learned_estimate_m"], float)
                and _is(value["gap_to_learned_estimate"], float)):
            return None
        return cls(**value)


@dataclass
class BoundsRecord:
    """Lower bounds on the optimum's longest hop (m; None: not computed) and the returned
    chain against them. ``BOUND_MODELS`` names the problem each holds for. The certified
    share and gap use the largest bound of either model (the quality gate's figure: a share
    of the corridor model's optimum where a corridor bound is the largest, and above 1 where
    the chain leaves the model and beats it); ``certified_capacity_share_by_model`` gives the
    share at each model's largest bound apart ({"verifier": ..., "corridor": ...}), and only
    the verifier's holds for every chain the verifier accepts."""

    straight_line_m: float
    detour_m: float | None
    region_graph_m: float | None
    relaxation_m: float | None
    certified_capacity_share: float | None      # bottleneck over the capacity at the largest bound
    gap_to_straight_line_bound: float | None    # longest hop over the straight-line bound, minus 1
    gap_to_certified_bound: float | None        # longest hop over the largest bound, minus 1
    region_graph_checks: list = field(default_factory=list)    # [{threshold_m, certified, emptied_hop, sweeps}]
    relaxation_checks: list = field(default_factory=list)      # [{threshold_m, certified, reason, relaxed_m}]
    certified_capacity_share_by_model: dict | None = None      # {"verifier": share, "corridor": share or None}

    _KEYS = ("bound_m", "gap_to_straight_line_bound", "gap_to_certified_bound", "certified_capacity_share",
             "region_graph_checks", "relaxation_checks")

    def holding_for(self, model: str) -> dict[str, float]:
        """The bounds computed that hold for ``model`` ("verifier" or "corridor"), by name."""
        return {name: value for name, value in self.values().items()
                if value is not None and BOUND_MODELS[name] == model}

    def values(self) -> dict[str, float | None]:
        return {"straight_line": self.straight_line_m, "detour": self.detour_m,
                "region_graph": self.region_graph_m, "relaxation": self.relaxation_m}

    def to_dict(self) -> dict:
        out = {"bound_m": self.values(), "gap_to_straight_line_bound": self.gap_to_straight_line_bound,
               "gap_to_certified_bound": self.gap_to_certified_bound,
               "certified_capacity_share": self.certified_capacity_share,
               "region_graph_checks": self.region_graph_checks, "relaxation_checks": self.relaxation_checks}
        if self.certified_capacity_share_by_model is not None:     # written since it exists
            out["certified_capacity_share_by_model"] = self.certified_capacity_share_by_model
        return out

    @classmethod
    def parse(cls, data: dict) -> BoundsRecord | None:
        """From the flat JSON form, where every key of the bounds is there and well typed."""
        if not all(k in data for k in cls._KEYS):
            return None
        b = data["bound_m"]
        if not (isinstance(b, dict) and set(b) == set(BOUND_MODELS) and _is(b["straight_line"], float)
                and b["straight_line"] is not None and all(_is(b[k], float) for k in BOUND_MODELS)):
            return None
        numbers = ("gap_to_straight_line_bound", "gap_to_certified_bound", "certified_capacity_share")
        if not all(_is(data[k], float) for k in numbers) or not all(
                isinstance(data[k], list) for k in ("region_graph_checks", "relaxation_checks")):
            return None
        by_model = data.get("certified_capacity_share_by_model")       # absent from older files
        if by_model is not None and not isinstance(by_model, dict):
            return None
        return cls(b["straight_line"], b["detour"], b["region_graph"], b["relaxation"],
                   data["certified_capacity_share"], data["gap_to_straight_line_bound"], data["gap_to_certified_bound"],
                   data["region_graph_checks"], data["relaxation_checks"],
                   by_model)


@dataclass
class SolveRecord:
    """What a solve did. Set by the stages that ran; ``None`` where a stage did not run."""

    # the start
    warm_start: str | None = None           # the warm start's name
    warm_start_fallback: str | None = None  # why the warm start gave way to the coarse grid chain
    prior: str | None = None                # where the movement term's prior came from
    proposal_order: list | None = None      # the start's proposals, in the order polished (their ranks)
    # the corridors
    corridor_kind: str | None = None        # the free-space decomposition used ("boxes", "iris", ...)
    regions: int | None = None              # its number of free regions
    corridor_decomposition: str | None = None   # how it was built: "grid" (one exact grid), "tiled", "iris"
    corridor_coverage: float | None = None  # the measured share of the reachable free space its regions cover
    # the NLP polish
    nlp_solves: int | None = None
    nlp_iterations: int | None = None
    nlp_status: list | None = None          # IPOPT's return status, one per solve
    # the arm2air pipeline
    candidates_polished: int | None = None
    candidates_screened_out: int | None = None  # skipped: their assignment bound could not win
    candidates_repaired: int | None = None
    topology_search: bool | None = None     # whether the windowed topology search ran
    winner: str | None = None               # the label of the returned chain's candidate
    gate: GateRecord | None = None
    bounds: BoundsRecord | None = None
    # the mixed-integer corridor model
    mi: list | None = None                  # each backend call's statistics (CorridorSolution.to_dict)
    backend: str | None = None              # micp: the backend that solved the model
    certified: bool | None = None           # micp: the corridor model's optimum was proven
    mi_longest_hop_m: float | None = None   # micp: the backend's longest hop
    mi_bottleneck_bps: float | None = None  # micp: its bottleneck capacity
    mi_bound_m: float | None = None         # micp: the backend's proven lower bound
    # the free-hop refinement (hops leave their single corridor region)
    free_hop_rounds: int | None = None      # its rounds that raised the bottleneck
    free_hop_gain: float | None = None      # the bottleneck share they added
    free_hop_fallbacks: int | None = None   # hops (over all rounds) that kept their corridor region
    # what is proven of the returned chain (``refine._certify``): {"model": "verifier" or "corridor",
    # "bound": the bound's name, "bound_m": a lower bound on that model's optimal longest hop, "gap":
    # the chain's longest hop over it, minus 1, and for "corridor" the verifier's own "verifier_bound_m"
    # and "verifier_gap"}; ``optimal`` only where the verifier's gap is closed
    certificate: dict | None = None
    # the clock
    ran_out_in: str | None = None           # the stage the time limit ran out in
    # a tracking step (``track``)
    track_step: int | None = None           # the step's index in its track
    track_path: str | None = None           # how it re-planned: "deploy", "light", "fallback", "resolve", "online"
    speed_limit_m: float | None = None      # how far each relay could move in the step (v_max dt)
    max_move_m: float | None = None         # the farthest any relay moved in the step
    speed_clipped: bool | None = None       # the method's chain broke the limit; its moves were cut to it
    # a method's own statistics (a baseline's planner, grid or MPC figures), by key
    method_stats: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The flat JSON form: one key per field that is set, the gate's and bounds' keys as
        always written, and ``method_stats``' keys beside them, in sorted order."""
        out = {name: getattr(self, name) for name in _KIND if getattr(self, name) is not None}
        if self.bounds is not None:
            out.update(self.bounds.to_dict())
        if self.gate is not None:
            out["gate"] = self.gate.to_dict()
        # keys in sorted order, so that a file reads and writes back the same whatever went where
        return dict(sorted({**out, **self.method_stats}.items(), key=lambda item: str(item[0])))

    @classmethod
    def from_dict(cls, data: dict) -> SolveRecord:
        """A record from its JSON form (see the module docstring); never raises on content."""
        rest = dict(data)
        rec = cls()
        if (bounds := BoundsRecord.parse(rest)) is not None:
            rec.bounds = bounds
            for key in BoundsRecord._KEYS:
                del rest[key]
            if bounds.certified_capacity_share_by_model is not None:
                del rest["certified_capacity_share_by_model"]
        if "gate" in rest and (gate := GateRecord.parse(rest["gate"])) is not None:
            rec.gate = gate
            del rest["gate"]
        for name, kind in _KIND.items():
            if name in rest and rest[name] is not None and _is(rest[name], kind):
                setattr(rec, name, rest.pop(name))
        rec.method_stats = rest
        return rec

    def count_nlp(self, iterations: int, status: str) -> None:
        """One more NLP solve."""
        self.nlp_solves = (self.nlp_solves or 0) + 1
        self.nlp_iterations = (self.nlp_iterations or 0) + iterations
        self.nlp_status = [*(self.nlp_status or []), status]

    # -- the former dict's interface, for one release -----------------------------------
    def __getitem__(self, key: str):
        _deprecated(key)
        return self.to_dict()[key]

    def get(self, key: str, default=None):
        _deprecated(key)
        return self.to_dict().get(key, default)

    def __contains__(self, key: str) -> bool:
        return key in self.to_dict()

    def keys(self):
        return self.to_dict().keys()

    def __setitem__(self, key: str, value) -> None:
        """A field by its key where the value fits it; any other key goes to ``method_stats``."""
        _deprecated(key)
        if key in _KIND and _is(value, _KIND[key]) and value is not None:
            setattr(self, key, value)
        else:
            self.method_stats[key] = value

    def update(self, *args, **kwargs) -> None:
        for key, value in dict(*args, **kwargs).items():
            self[key] = value


def _is(value, kind) -> bool:
    """``value`` is None or of ``kind`` as JSON gives it (an int counts as a float, a bool as
    neither), numpy scalars as their Python kind."""
    if value is None:
        return True
    if kind is float:
        return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if kind is int:
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if kind is bool:
        return isinstance(value, (bool, np.bool_))
    return isinstance(value, kind)


# The plain fields' JSON kinds, by name (the gate, the bounds and method_stats are parsed apart).
_KIND = {f.name: kind for f in fields(SolveRecord)
         if (kind := {"str | None": str, "int | None": int, "bool | None": bool, "float | None": float,
                      "list | None": list, "dict | None": dict}.get(f.type)) is not None}


def _deprecated(key: str) -> None:
    warnings.warn(f"Result.solver[{key!r}] is deprecated: read the SolveRecord's fields (e.g. res.solver.gate, "
                  f"res.solver.method_stats) instead", DeprecationWarning, stacklevel=3)
