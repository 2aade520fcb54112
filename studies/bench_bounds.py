"""How tight are the quality gate's certificates, and what does a check cost? Each lower bound
on the optimum's longest hop, as a share of the certified teacher's, on the test maps.

    python -m studies.bench_bounds [--splits planning-test,comm-holdout] [--maps 0]
                                   [--sweeps 2,8] [--teachers communication]

Per map, the largest threshold each certificate proves no chain meets, found by bisection
(to 1e-4 of the teacher's longest hop; 1e-3 for the relaxation, a cone program per step):
the straight-line bound, the detour bound, the region-graph bound at each sweep count of
``--sweeps``, and the corridor model's convex relaxation (at its reach pruning). Each share
is at most 1 where the bound is sound: the teacher is a chain of the corridor model
(``communication``: the certified ``micp`` optimum, polished in its regions). Prints the share
per map and, per certificate, the loosest, the next and the median share, and the median
time of a check that certifies (at 0.99 of the teacher's longest hop) and of one that does
not (at 1.0). A certificate above the teacher's longest hop is reported as unsound, and the
run exits non-zero.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import arm2air_opt as ao

from ._runs import parse_counts

__all__ = ["main"]

_TOL = 1e-4
_TOL_RELAXATION = 1e-3


def _largest_certified(certifies, reference: float, tol: float) -> float:
    """The largest threshold in [0, 1.001 reference] that ``certifies`` (monotone: certified
    below some threshold, not above), by bisection to ``tol`` of ``reference``."""
    lo, hi = 0.0, 1.001 * reference
    if certifies(hi):
        return hi
    while hi - lo > tol * reference:
        mid = 0.5 * (lo + hi)
        if certifies(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _timed(check, threshold: float, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        check(threshold)
        best = min(best, time.perf_counter() - t)
    return best


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_bounds", description=__doc__.split("\n\n")[0])
    p.add_argument("--splits", default="planning-test,comm-holdout")
    p.add_argument("--maps", type=int, default=0, help="first K maps of each split (default: all)")
    p.add_argument("--sweeps", default="2,8", help="comma-separated sweep counts of the region graph")
    p.add_argument("--teachers", choices=["communication", "pipeline"], default="communication",
                   help="the reference chains: the certified micp optimum, or the pipeline's chain from the "
                        "coarse start (not certified; a smoke test)")
    p.add_argument("--workers", type=int, default=2, help="processes for teachers not yet cached")
    args = p.parse_args(argv)
    sweeps = parse_counts(args.sweeps, "--sweeps", least=1)
    if not sweeps:
        raise SystemExit("error: --sweeps: give at least one sweep count")
    from arm2air_learn import build_teachers

    names = ["straight line", "detour"] + [f"region graph x{s}" for s in sweeps] + ["relaxation"]
    shares = {name: [] for name in names}
    t_yes = {name: [] for name in names[2:]}
    t_no = {name: [] for name in names[2:]}
    unsound = []
    for split in [s for s in args.splits.split(",") if s]:
        scenarios = ao.split_scenarios(split)
        scenarios = scenarios[: args.maps] if args.maps else scenarios
        teachers = build_teachers(scenarios, args.teachers, workers=args.workers, progress=True)
        for t in teachers:
            scn = t.scenario
            d = float(ao.evaluate(scn, t.chain).d_max_m)
            problem = ao.build_corridor_problem(scn, ao.free_space_corridors(scn))
            checks = {f"region graph x{s}": (lambda T, s=s: ao.region_graph_bound(problem, T, sweeps=s).certified)
                      for s in sweeps}
            checks["relaxation"] = lambda T: ao.relaxation_bound(problem, T).certified
            found = {"straight line": ao.straight_line_bound(scn), "detour": ao.detour_bound(scn, d)}
            for name, check in checks.items():
                found[name] = _largest_certified(check, d, _TOL_RELAXATION if name == "relaxation" else _TOL)
                t_yes[name].append(_timed(check, 0.99 * d))
                t_no[name].append(_timed(check, d))
            row = []
            for name in names:
                share = found[name] / d
                shares[name].append(share)
                row.append(f"{share:.4f}")
                if share > 1 + 1e-6:
                    unsound.append(f"{split} {scn.provenance.seed}: {name} at {share:.6f}")
            print(f"  {split} {scn.provenance.seed}: " + "  ".join(f"{n} {v}" for n, v in zip(names, row)), flush=True)
    print(f"\nshare of the {args.teachers} teacher's longest hop that each certificate proves "
          f"({len(shares[names[0]])} maps)")
    print(f"{'certificate':>18s}  loosest  next    median  certifying check  failing check")
    for name in names:
        s = np.sort(shares[name])
        timing = (f"{1e3 * statistics.median(t_yes[name]):10.2f} ms  {1e3 * statistics.median(t_no[name]):9.2f} ms"
                  if name in t_yes else "")
        print(f"{name:>18s}  {s[0]:.4f}   {s[min(1, len(s) - 1)]:.4f}  {np.median(s):.4f}  {timing}")
    for line in unsound:
        print("UNSOUND:", line)
    return 1 if unsound else 0


if __name__ == "__main__":
    raise SystemExit(main())
