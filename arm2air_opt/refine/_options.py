"""``RefineOptions``: the settings of the refinement pipeline and of the NLP polish every
method shares. Why each default is what it is: ``docs/decisions.md``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import _validate as v
from .._errors import InputError, ScenarioError
from ..model.backends import BACKENDS
from ._nlp import NLPWeights

__all__ = ["RefineOptions"]


@dataclass(frozen=True)
class RefineOptions:
    """Settings of the pipeline. ``quality_slack``, ``learned_slack``, ``overfly_samples``,
    ``topology_steps`` and the rank weights were selected on the validation split; the others
    were set while developing and not tuned on a split."""

    corridor_method: str = "auto"          # "boxes", "iris" or "auto"
    weights: NLPWeights = field(default_factory=NLPWeights)   # the NLP polish's objective weights
    lateral_samples: int = 4               # geometrically diverse candidates
    # Candidates at the corridor's ceiling, over the roofs below it (``_pipeline._candidates``):
    # the count with the fewest topology searches within the quota, `python -m studies.tune_refine`.
    overfly_samples: int = 5
    # The topology search is skipped when the bottleneck is within this share of the capacity at
    # a certified lower bound on the longest hop: the slack with the fewest topology searches
    # within the quality quota, `python -m studies.tune_refine`.
    quality_slack: float = 0.015
    # Or within this share of the capacity at the warm start's (uncertified) estimate of the
    # optimum's longest hop, once every hypothesis is polished; None: no estimate is trusted, as
    # no slack saved a search (`python -m studies.tune_refine`).
    learned_slack: float | None = None
    # The warm start's proposals are polished in ``geometric_order`` (None: in the start's own
    # rank): the longest hop plus these weights times the repair's region violation (m), the
    # repaired assignment's cone bound (m) and -log of the start's probability of the proposal;
    # the lowest top-1 relay error, `python -m studies.tune_rank`.
    rank_violation_weight: float | None = 0.1
    rank_bound_weight: float = 1.0
    rank_surprise_weight: float = 1.0
    # Whether the gate may use the detour bound besides the straight-line bound (both certified
    # for every verified chain; the detour bound is computed once, when a chain misses the other).
    detour_bound: bool = True
    # And the region-graph bound (``bounds.region_graph_bound``, certified for the corridor model;
    # a few ms, tried for every candidate that is the best so far; `python -m studies.bench_bounds`).
    region_graph_bound: bool = True
    # Its sweeps at most (it stops earlier once a sweep leaves the boxes as they were): tightness
    # against the cost of a check, `python -m studies.bench_bounds --sweeps 2,4,8,16`.
    region_graph_sweeps: int = 8
    # And the corridor model's convex relaxation (``bounds.relaxation_bound``, certified for the
    # corridor model; a cone program, tried once every proposal is polished and after each
    # topology step that gains, before the learned estimate is trusted).
    relaxation_bound: bool = True
    # Topology search: (chain-index window, overlap-graph rings) of each restriction, tried in
    # turn while each gains; one ring from the start, as a ring-less first step can end the
    # search on a map whose optimum lies one region over.
    topology_steps: tuple[tuple[int, int], ...] = ((1, 1),)
    topology_backend: str = "highs"        # exact, and takes a cutoff (``CUTOFF_BACKENDS``)
    # Where a feasible chain is known, each search MILP (for a gain of 0.5 %) may take at most this
    # (seconds; None: all the time left): on the test maps they take 0.1-0.7 s, at 15 relays up to
    # 0.9 s on a loaded machine, where a 1 s limit lost a gain of 3.5 %. Without a feasible chain
    # the search has all the time left (docs/decisions.md).
    topology_gain_limit_s: float | None = 5.0
    # One outer-approximation round: the topology search needs only the MILP's assignment, and
    # the NLP polish then meets the exact geometry.
    topology_backend_options: dict = field(default_factory=lambda: {"oa_rounds": 1})
    # The topology search's model in compact form (``to_conic_mip``): faster with HiGHS, the same
    # chains. ``micp`` keeps the full form, which SCIP solves faster.
    topology_compact: bool = True
    mi_form: str = "bigm"                  # how ``to_conic_mip`` writes the model: "bigm" or "hull"
    adjust_rounds: int = 3                 # endpoint adjustment's polishes at most (each must gain)
    # A chain that passed the gate before any topology search is still adjusted (one polish more)
    # where its certified capacity share (its bottleneck over the capacity at the certified bound)
    # is below this: 1 adjusts every passed chain, 0 none, 0.99 all but those already certified
    # within 1 %.
    adjust_below_share: float = 0.99
    # The free-hop refinement (``_free_hops``) after the corridor stages: rounds at most (0: off;
    # each must raise the bottleneck), each hop's trust box (a share of r_max beyond its ends),
    # its separating planes and pivot rows at most, and the distance (a share of r_max) within
    # which a box gets a pivot row rather than a plane (``corridors.hop_regions``).
    free_hop_rounds: int = 8
    free_hop_margin_share: float = 0.25
    free_hop_planes: int = 6
    free_hop_pivots: int = 4
    free_hop_pivot_share: float = 0.1

    def __post_init__(self) -> None:
        if self.topology_backend not in BACKENDS:
            raise InputError("topology_backend", self.topology_backend, f"must be one of {list(BACKENDS)}")
        for name in ("detour_bound", "region_graph_bound", "relaxation_bound", "topology_compact"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(name, getattr(self, name), "must be True or False")
        if not isinstance(self.weights, NLPWeights):
            raise InputError("weights", self.weights, "must be an NLPWeights")
        for name in ("lateral_samples", "overfly_samples", "adjust_rounds", "region_graph_sweeps", "free_hop_rounds",
                     "free_hop_planes", "free_hop_pivots"):
            value, least = getattr(self, name), 1 if name in ("region_graph_sweeps", "free_hop_planes") else 0
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise InputError(name, value, f"must be an integer of at least {least}")
        for name in ("rank_violation_weight", "rank_bound_weight", "rank_surprise_weight"):
            if getattr(self, name) is None and name == "rank_violation_weight":
                continue
            try:
                v.non_negative(getattr(self, name), name)
            except ScenarioError as exc:        # an option, not a scenario field
                raise InputError(exc.field, exc.value, exc.problem) from None
        for name in ("quality_slack", "learned_slack"):
            value = getattr(self, name)
            if value is None and name == "learned_slack":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not -0.5 < value < 1.0:
                raise InputError(name, value, "must be a number in (-0.5, 1)")
        limit = self.topology_gain_limit_s
        if limit is not None and (isinstance(limit, bool) or not isinstance(limit, (int, float)) or not limit > 0):
            raise InputError("topology_gain_limit_s", limit, "must be a positive number of seconds or None")
        share = self.adjust_below_share
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.0 <= share <= 1.0:
            raise InputError("adjust_below_share", share, "must be a number in [0, 1]")
        for name in ("free_hop_margin_share", "free_hop_pivot_share"):
            share = getattr(self, name)
            if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.0 < share <= 1.0:
                raise InputError(name, share, "must be a number in (0, 1]")
