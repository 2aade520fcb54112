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
    weights: NLPWeights = field(default_factory=NLPWeights)
    lateral_samples: int = 4               # geometrically diverse candidates
    # And chains at the corridor's ceiling, over the roofs below it (``_refine._candidates``).
    # Selected on the validation split by `python -m studies.tune_refine`: 0, 1, 3, 5 and 7 of
    # them gave 8, 8, 6, 5 and 5 topology searches, each 29/30 within 1 %.
    overfly_samples: int = 5
    # The topology search is skipped when the bottleneck capacity is at least (1 - slack) times
    # the capacity at a certified lower bound on the longest hop (so at least that share of the
    # optimum's); selected on the validation split by `python -m studies.tune_refine`: 0.01 kept
    # 30/30 within 1 % with 6 searches, 0.015 29/30 with 5, 0.02 28/30 (below the quota).
    quality_slack: float = 0.015
    # Or at least (1 - learned_slack) times the capacity at the warm start's estimate of the
    # optimum's longest hop (uncertified; None: never trust an estimate), once every hypothesis
    # of the start is polished. Selected on the validation split by `python -m studies.tune_refine`
    # with the shipped learned start: since the region-graph bound certifies the chains the
    # estimate used to pass, 0.01 and 0.02 saved no search there, so no estimate is trusted.
    learned_slack: float | None = None
    # The warm start's proposals are polished in geometric order (``geometric_order``), not in
    # the start's own rank (None: keep it): by the longest hop, plus this weight times how far
    # the repair's regions are violated (m), plus ``rank_bound_weight`` times the repaired
    # assignment's cone bound (m, ``_assignment_bound``), plus ``rank_surprise_weight`` times
    # -log of the start's probability of the proposal (where it gives one). Selected on the
    # validation split by `python -m studies.tune_rank` with the shipped learned start and the
    # certified teachers (30 of 30): top-1 relay RMSE 2.47 m there (0.3 / 0.5 / 2, selected
    # while one teacher was an uncertified incumbent: 2.57 m; the score head's rank 3.45 m;
    # the straight chain 3.08 m).
    rank_violation_weight: float | None = 0.1
    rank_bound_weight: float = 1.0
    rank_surprise_weight: float = 1.0
    # Whether the gate may use the detour bound besides the straight-line bound (both are
    # certified; the detour bound costs a few ms, once, when a chain misses the other).
    detour_bound: bool = True
    # And the region-graph bound (``_region_graph_bound``, certified for the corridor model; 1-5
    # ms, tried for every candidate that is the best so far).
    region_graph_bound: bool = True
    # Its sweeps at most (it stops earlier once a sweep leaves the boxes as they were): on the
    # 39 test maps 2, 4, 8 and 16 sweeps reached 0.978, 0.984, 0.986 and 0.987 of the
    # optimum's longest hop on the loosest map; a check that certifies nothing, at the
    # optimum, takes 5 ms at 2 sweeps and 16 ms at 8 (`python -m studies.bench_bounds`).
    region_graph_sweeps: int = 8
    # And the corridor model's convex relaxation (``_relaxation_bound``, certified; 5-20 ms,
    # tried once every proposal is polished and after each topology step that gains, before the
    # learned estimate is trusted).
    relaxation_bound: bool = True
    # Topology search: (chain-index window, overlap-graph rings) of each restriction tried,
    # in turn while each gains. One ring from the start: on the validation split the ring-less
    # first step found nothing on the maps whose optimum lies one region over, and the search
    # ended there (29/30 within 1 %, worst 96.6 %; with one ring 30/30, worst 99.5 %, no slower).
    topology_steps: tuple[tuple[int, int], ...] = ((1, 1),)
    topology_backend: str = "highs"
    # One outer-approximation round: the topology search needs the MILP's assignment, and the
    # NLP polish then meets the exact geometry; more rounds cost 3-4x the time and changed the
    # polished bottleneck on none of eight comm-holdout and planning-test maps tried.
    topology_backend_options: dict = field(default_factory=lambda: {"oa_rounds": 1})
    # The topology search's model in compact form (``to_conic_mip``): on the 13 test maps that
    # search, the solve's per-map best of two interleaved passes fell from 0.36 to 0.27 s on
    # comm-holdout 40025 and from 0.48 to 0.43 s on 40005 (HiGHS), one map rose (40011: 0.64 to
    # 0.70 s), and every chain's bottleneck stayed within 2e-6 of its own. ``micp`` keeps the
    # full form, which SCIP solves faster.
    topology_compact: bool = True
    mi_form: str = "bigm"
    adjust_rounds: int = 3
    # A chain that passed the gate before any topology search is still adjusted (one polish
    # more, about 15 ms) where its certified capacity share (its bottleneck over the capacity at
    # the certified bound) is below this: 1 adjusts every passed chain, 0 none. At 0.99 a chain
    # is left as it is only where its certificate already holds it within 1 %. On the
    # validation split (two interleaved passes) the median solve took 0.069 s with 0, 0.075 s
    # with 0.99 and 0.076 s with 1, all 30 maps within 1 % of the optimum each time; on
    # planning-test 30008, passed at a share of 0.980, 0 ended at 0.9899 of the optimum.
    adjust_below_share: float = 0.99

    def __post_init__(self) -> None:
        if self.topology_backend not in BACKENDS:
            raise InputError("topology_backend", self.topology_backend, f"must be one of {list(BACKENDS)}")
        for name in ("detour_bound", "region_graph_bound", "relaxation_bound", "topology_compact"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(name, getattr(self, name), "must be True or False")
        if not isinstance(self.weights, NLPWeights):
            raise InputError("weights", self.weights, "must be an NLPWeights")
        for name in ("lateral_samples", "overfly_samples", "adjust_rounds", "region_graph_sweeps"):
            value, least = getattr(self, name), 1 if name == "region_graph_sweeps" else 0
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
        share = self.adjust_below_share
        if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0.0 <= share <= 1.0:
            raise InputError("adjust_below_share", share, "must be a number in [0, 1]")
