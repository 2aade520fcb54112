"""How good is the learned start itself, before any refinement? Direct relay error of the
transformer's proposals against the teachers of held-out maps, beside the evenly spaced
straight chain.

    python -m studies.bench_learned_start [--splits comm-holdout,planning-test]
                                          [--teachers communication] [--checkpoint DIR]

Per split: the relay RMSE (per map, then the mean over maps, as the paper's Table) of the
top-ranked hypothesis, of the best of the K hypotheses (an oracle: it knows the teacher), and
of the straight chain; on how many maps top-1 beats the straight chain; the line-of-sight
blocked hops of the raw chains (top-1 and straight); and the detour side: on maps whose
teacher leaves the gateway-target line by more than 2 m on average, the share where top-1
(and where the best hypothesis) leaves it on the same side. The estimate of the optimum's
longest hop is compared with the teacher's (median and 10-90 % range of the relative error).
Teachers: ``communication`` (the certified optimum, ``micp``) or ``pipeline`` (see
``arm2air_learn._teachers``), built once and cached.
"""

from __future__ import annotations

import argparse

import numpy as np

import arm2air_opt as ao

__all__ = ["main", "lateral_offset"]


def lateral_offset(scn: ao.Scenario, relays: np.ndarray) -> float:
    """Mean signed horizontal distance (m) of the relays from the gateway-target line
    (positive to the left of the direction of travel)."""
    axis = (scn.target - scn.gateway)[:2]
    n = np.linalg.norm(axis)
    if n == 0:
        return 0.0
    left = np.array([-axis[1], axis[0]]) / n
    return float(np.mean((np.asarray(relays)[:, :2] - scn.gateway[:2]) @ left))


def _rmse(a, b) -> float:
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=1))))


def _blocked(scn: ao.Scenario, relays) -> int:
    return int(np.sum(~ao.evaluate(scn, ao.as_chain(scn, relays)).hop_los))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_learned_start", description=__doc__.split("\n\n")[0])
    p.add_argument("--splits", default="comm-holdout,planning-test")
    p.add_argument("--teachers", choices=["communication", "pipeline"], default="communication")
    p.add_argument("--checkpoint", default=None, help="checkpoint folder (default: the shipped one)")
    p.add_argument("--workers", type=int, default=2, help="processes for teachers not yet cached")
    args = p.parse_args(argv)
    from arm2air_learn import TransformerWarmStart, build_teachers

    provider = TransformerWarmStart.from_checkpoint(args.checkpoint)
    for split in [s for s in args.splits.split(",") if s]:
        teachers = build_teachers(ao.split_scenarios(split), args.teachers, workers=args.workers, progress=True)
        top1, best, straight, blocked1, blocked_s, est_err = [], [], [], [], [], []
        side1 = side_best = detours = 0
        for t in teachers:
            scn, y = t.scenario, t.relays
            prop = provider.proposals(scn)
            errs = [_rmse(h, y) for h in prop.relays]
            line = ao.straight_chain(scn)[1:-1]
            top1.append(errs[0])
            best.append(min(errs))
            straight.append(_rmse(line, y))
            blocked1.append(_blocked(scn, prop.relays[0]))
            blocked_s.append(_blocked(scn, line))
            if prop.longest_hop_estimate_m is not None:
                est_err.append(prop.longest_hop_estimate_m / ao.evaluate(scn, t.chain).d_max_m - 1.0)
            side = lateral_offset(scn, y)
            if abs(side) > 2.0:
                detours += 1
                side1 += np.sign(lateral_offset(scn, prop.relays[0])) == np.sign(side)
                side_best += np.sign(lateral_offset(scn, prop.relays[int(np.argmin(errs))])) == np.sign(side)
        top1, best, straight = map(np.array, (top1, best, straight))
        k = provider.model.config.hypotheses
        print(f"\n{split}: {len(teachers)} maps with a {args.teachers} teacher, K = {k} hypotheses")
        print(f"  relay RMSE (mean over maps): top-1 {top1.mean():.2f} m, best of {k} {best.mean():.2f} m, "
              f"straight chain {straight.mean():.2f} m")
        print(f"  top-1 better than the straight chain on {int(np.sum(top1 < straight))}/{len(top1)} maps")
        print(f"  blocked hops of the raw chains: top-1 {sum(blocked1)}, straight chain {sum(blocked_s)}")
        if detours:
            print(f"  detour side (maps whose teacher leaves the line by > 2 m: {detours}): top-1 on the "
                  f"teacher's side {side1}/{detours}, best hypothesis {side_best}/{detours}")
        if est_err:
            e = np.array(est_err)
            print(f"  longest-hop estimate vs the teacher's: median {np.median(e):+.3f}, "
                  f"10-90 % [{np.percentile(e, 10):+.3f}, {np.percentile(e, 90):+.3f}]")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
