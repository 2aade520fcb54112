"""Build (or load from the cache) the source-domain skeleton dataset.

    python -m arm2air_learn.source --n 10000 --seed 0 [--out DIR] [--workers 2]
"""

from __future__ import annotations

import argparse
import sys
import time

from arm2air_opt import InputError

from ._source import build_source_dataset, default_cache_dir

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m arm2air_learn.source", description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10000, help="number of skeletons (default 10000)")
    parser.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    parser.add_argument("--out", default=None, help=f"cache directory (default $ARM2AIR_CACHE or {default_cache_dir()})")
    parser.add_argument("--workers", type=int, default=2, help="planning processes (default 2)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        data = build_source_dataset(args.n, args.seed, args.out, args.workers, progress=not args.quiet)
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    st = data.stats
    print(f"generation time: {st.get('generation_time_s', float('nan')):.1f} s "
          f"(this call: {wall:.1f} s{', loaded from cache' if wall < 0.5 * st.get('generation_time_s', 0) else ''})")
    print(f"motions planned: {st.get('motions_planned')}  failed: {st.get('motions_failed')}  "
          f"(attempted {st.get('motions_attempted')}, kept {st.get('motions_kept')}; outcomes {st.get('outcomes')})")
    print(f"skeletons: {len(data)}  points per skeleton (padded): {data.points.shape[1]}  "
          f"scenes: {len(data.scene_n_boxes)}")
    print("per arm: " + ", ".join(f"{name} {int((data.arm == i).sum())}" for i, name in enumerate(data.arm_names)))
    print(f"seed {data.config.get('seed')}, waypoints per motion {data.config.get('waypoints')}, "
          f"planner {data.config.get('planner')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
