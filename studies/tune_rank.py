"""Select the order in which the pipeline polishes the learned start's hypotheses, on the
validation split.

    python -m studies.tune_rank [--split val] [--maps 0] [--weights 0,0.1,0.2,0.3,0.5,1,2,5]
                                [--teachers pipeline] [--checkpoint DIR] [--out runs/tune_rank]

The shipped learned start proposes K hypotheses, ranked by its score head. The pipeline
(``RefineOptions.rank_violation_weight``) instead orders them by ``ao.geometric_order``: the
longest hop plus a weight times how far the repair's regions are violated (m). For each weight
of ``--weights`` (and ``off``: the score head's rank) this prints, over the split's maps, the
mean relay RMSE of the first hypothesis against the teacher and on how many maps it beats
the evenly spaced straight chain. The adopted weight has the lowest mean RMSE (ties: the
smaller weight). Teachers: ``pipeline`` (cached, see ``arm2air_learn._teachers``) or
``communication`` (the certified optimum). Writes ``summary.csv`` and ``run.json``.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

import arm2air_opt as ao
from studies._runs import parse_numbers, write_run_info

__all__ = ["main", "top1_errors"]


def top1_errors(provider, teachers, weights: list[float | None]) -> tuple[dict, np.ndarray]:
    """({weight: per-map RMSE (m) of the first hypothesis in that order}, per-map RMSE of the
    straight chain); weight None is the provider's own rank."""
    from studies.ablation import relay_rmse

    errors: dict = {w: [] for w in weights}
    straight = []
    for t in teachers:
        scn = t.scenario
        hypotheses = provider.proposals(scn).relays
        err = [relay_rmse(h, t.relays) for h in hypotheses]
        problem = ao.build_corridor_problem(scn, ao.free_space_corridors(scn))
        chains = [ao.as_chain(scn, h) for h in hypotheses]
        for w in weights:
            errors[w].append(err[0] if w is None else err[int(ao.geometric_order(problem, chains, w)[0])])
        straight.append(relay_rmse(ao.straight_chain(scn)[1:-1], t.relays))
    return {w: np.array(v) for w, v in errors.items()}, np.array(straight)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.tune_rank", description=__doc__.split("\n\n")[0])
    p.add_argument("--split", default="val")
    p.add_argument("--maps", type=int, default=0, help="the split's first maps only (0 = all)")
    p.add_argument("--weights", default="0,0.1,0.2,0.3,0.5,1,2,5")
    p.add_argument("--teachers", choices=["pipeline", "communication"], default="pipeline")
    p.add_argument("--checkpoint", default=None, help="checkpoint folder (default: the shipped one)")
    p.add_argument("--workers", type=int, default=2, help="processes for teachers not yet cached")
    p.add_argument("--out", default="runs/tune_rank")
    args = p.parse_args(argv)
    if args.split not in ao.SPLITS:
        raise SystemExit(f"error: --split: {args.split!r} is not one of {sorted(ao.SPLITS)}")
    weights = parse_numbers(args.weights, "--weights")
    if any(w < 0 for w in weights):
        raise SystemExit(f"error: --weights: {args.weights!r} must be numbers >= 0")
    from arm2air_learn import TransformerWarmStart, build_teachers

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_run_info(out, "tune_rank", {**vars(args), "out": str(out)})
    provider = TransformerWarmStart.from_checkpoint(args.checkpoint)
    maps = ao.split_scenarios(args.split)
    teachers = build_teachers(maps[: args.maps] if args.maps > 0 else maps, args.teachers, workers=args.workers,
                              progress=True)
    errors, straight = top1_errors(provider, teachers, [None, *weights])
    rows = [{"order": "score head" if w is None else f"geometric, weight {w:g}", "weight": "" if w is None else w,
             "maps": len(e), "top1_rmse_m": round(float(e.mean()), 4), "beats_straight": int(np.sum(e < straight))}
            for w, e in errors.items()]
    print(f"\n{args.split}: {len(teachers)} maps, {args.teachers} teachers; straight chain {straight.mean():.2f} m")
    for r in rows:
        print(f"  {r['order']:24s} top-1 RMSE {r['top1_rmse_m']:.2f} m, beats the straight chain on "
              f"{r['beats_straight']}/{r['maps']}")
    best = min(weights, key=lambda w: (round(float(errors[w].mean()), 6), w))
    print(f"adopted: rank_violation_weight = {best:g} (RefineOptions default: "
          f"{ao.RefineOptions().rank_violation_weight})")
    with open(out / "summary.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
