"""Train the transfer platform, one stage at a time or all of them.

    python -m arm2air_learn.train STAGE --out DIR [--init CKPT] [--epochs E] [--maps K] [--seed S]
    python -m arm2air_learn.train all --out DIR        # pretrain -> adapt -> commft, default checkpoint

STAGE is pretrain, adapt, commft, scratch or full (see :mod:`arm2air_learn._training`).
``--maps K`` takes the first K maps of the train split (all 90 by default). Teachers and
the source dataset are built on first use and cached (``$ARM2AIR_CACHE``). ``all`` writes
DIR/pretrain, DIR/adapt, DIR/commft and the shipping copy of the last one (adapters
merged, float16) to ``--default-dir`` (the package's default checkpoint unless told).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import arm2air_opt as ao
from arm2air_opt import InputError

from ._teachers import TEACHER_KINDS

__all__ = ["main", "STAGE_DEFAULTS"]

# Per-stage defaults: (epochs, batch size, peak learning rate).
STAGE_DEFAULTS = {
    "pretrain": (3, 16, 5e-4),
    "adapt": (5, 16, 2e-3),
    "commft": (8, 16, 1e-3),
    "scratch": (20, 16, 1e-3),
    "full": (20, 16, 5e-4),
}
_TEACHER_OF = {"adapt": "geometric"}      # commft: --commft-teachers; scratch/full: --teachers


def _settings(stage: str, args, epochs: int | None = None):
    from ._training import TrainSettings

    e, b, lr = STAGE_DEFAULTS[stage]
    return TrainSettings(epochs=epochs or args.epochs or e, batch_size=args.batch_size or b, lr=args.lr or lr,
                         seed=args.seed, threads=args.threads, max_steps=args.max_steps,
                         log_every=0 if args.quiet else 10)


def _stage(stage: str, out: Path, args, init=None, epochs: int | None = None):
    from ._provider import load_source_library
    from ._teachers import build_teachers
    from ._training import run_stage, source_samples, teacher_samples

    if stage in ("adapt", "commft", "full") and init is None:
        raise InputError("--init", None, f"stage {stage!r} needs --init CKPT")
    settings = _settings(stage, args, epochs)
    rng = np.random.default_rng(args.seed)
    meta: dict = {}
    val = None
    if stage == "pretrain":
        from ._source import build_source_dataset

        data = build_source_dataset(args.source_n, args.source_seed, workers=args.workers, progress=not args.quiet)
        pick = np.sort(rng.choice(len(data), size=min(args.source_samples, len(data)), replace=False))
        samples = source_samples(data, args.relays, rng=rng, indices=pick, prior=args.source_prior)
        meta.update(source_n=args.source_n, source_seed=args.source_seed, source_samples=len(samples),
                    source_prior=args.source_prior)
    else:
        kind = _TEACHER_OF.get(stage, args.commft_teachers if stage == "commft" else args.teachers)
        maps = ao.split_scenarios("train", relays=args.relays)[: args.maps]
        if args.extra_pairs:
            from ._teachers import endpoint_variants

            maps = maps + [v for m in maps for v in endpoint_variants(m, args.extra_pairs)]
        teachers = build_teachers(maps, kind, workers=args.workers, progress=not args.quiet)
        library = load_source_library(args.library)
        samples = teacher_samples(teachers, library, rng=rng, cloud_draws=args.cloud_draws,
                                  mirror=not args.no_mirror)
        meta.update(teachers=kind, maps=len(maps), maps_with_teacher=len(teachers), extra_pairs=args.extra_pairs)
        if args.val_maps:
            vmaps = ao.split_scenarios("val", relays=args.relays)[: args.val_maps]
            val = teacher_samples(build_teachers(vmaps, kind, workers=args.workers, progress=not args.quiet),
                                  library, rng=np.random.default_rng(args.seed + 1), swap=False, mirror=False)
            meta["val_maps"] = len(vmaps)
    res = run_stage(stage, samples, settings, init=init, val=val, out_dir=out, progress=not args.quiet, meta=meta)
    last = res.log[-1] if res.log else {}
    kept = next((r for r in res.log if r.get("best")), last)
    print(f"{stage}: {len(samples)} samples, {res.trainable:,} / {res.total:,} trainable, "
          f"{len(res.log)} epochs, final train rmse (best of K) {last.get('train_rmse', float('nan')):.3f} m, "
          f"kept epoch {kept.get('epoch', '-')} (val rmse {kept.get('val_rmse', float('nan')):.3f} m), "
          f"train time {res.train_time_s:.1f} s -> {out}")
    return res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m arm2air_learn.train", description=__doc__.splitlines()[0])
    p.add_argument("stage", choices=["pretrain", "adapt", "commft", "scratch", "full", "all"])
    p.add_argument("--out", required=True, help="output folder (a checkpoint, or one per stage for 'all')")
    p.add_argument("--init", default=None, help="initial checkpoint folder (adapt, commft, full)")
    p.add_argument("--epochs", type=int, default=None, help="epochs (default per stage, see STAGE_DEFAULTS)")
    p.add_argument("--max-steps", type=int, default=None, help="stop each stage after this many steps")
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--maps", type=int, default=90, help="first K maps of the train split (default 90)")
    p.add_argument("--val-maps", type=int, default=30,
                   help="first K maps of the val split: the val curve, and the epoch whose weights are kept")
    p.add_argument("--teachers", choices=list(TEACHER_KINDS), default="pipeline",
                   help="teachers of scratch/full (adapt: geometric; commft: --commft-teachers)")
    p.add_argument("--commft-teachers", choices=["pipeline", "communication"], default="pipeline",
                   help="teachers of commft: the refinement from the coarse start (about 2 s a map, the "
                        "certified optimum within 0.01 %% on the test maps) or the certified optimum (micp)")
    p.add_argument("--no-mirror", action="store_true", help="leave out the mirror-image target samples")
    p.add_argument("--extra-pairs", type=int, default=2,
                   help="other gateway-target pairs per training map, each with its own teacher (default 2)")
    p.add_argument("--relays", type=int, default=7)
    p.add_argument("--cloud-draws", type=int, default=2, help="point-cloud draws per target sample")
    p.add_argument("--source-n", type=int, default=10000, help="source dataset size (cached)")
    p.add_argument("--source-seed", type=int, default=0)
    p.add_argument("--source-samples", type=int, default=8000, help="source skeletons used in pretraining")
    p.add_argument("--source-prior", choices=["mixed", "other-motion", "same-motion"], default="mixed",
                   help="skeleton tokens of the source task (see arm2air_learn._training)")
    p.add_argument("--library", default=None, help="source library .npz (default: the shipped one)")
    p.add_argument("--library-size", type=int, default=256, help="'all': skeletons in a newly written library")
    p.add_argument("--new-library", action="store_true",
                   help="'all': build a new source library first (into OUT/library.npz; into the package "
                        "with --update-shipped)")
    p.add_argument("--pretrain-epochs", type=int, default=None, help="'all' only")
    p.add_argument("--adapt-epochs", type=int, default=None, help="'all' only")
    p.add_argument("--commft-epochs", type=int, default=None, help="'all' only")
    p.add_argument("--commft-maps", type=int, default=None, help="'all' only: maps of commft (default --maps)")
    p.add_argument("--default-dir", default=None,
                   help="'all': also write the final checkpoint there (the package's own with --update-shipped)")
    p.add_argument("--update-shipped", action="store_true",
                   help="'all': overwrite the shipped default checkpoint (and library, with --new-library) "
                        "in the package data; without it training never touches the package")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1: steadiest on a shared CPU)")
    p.add_argument("--workers", type=int, default=2, help="processes for teachers and source data")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    out = Path(args.out)
    try:
        if args.stage != "all":
            _stage(args.stage, out, args, init=args.init)
            return 0
        from ._provider import DEFAULT_CHECKPOINT, SOURCE_LIBRARY
        from ._training import save_compact_checkpoint, write_library

        times = {}
        if args.library is None and (args.new_library or not SOURCE_LIBRARY.is_file()):
            from ._source import build_source_dataset

            library = SOURCE_LIBRARY if args.update_shipped else out / "library.npz"
            out.mkdir(parents=True, exist_ok=True)
            data = build_source_dataset(args.source_n, args.source_seed, workers=args.workers, progress=not args.quiet)
            write_library(data, library, args.library_size, rng=np.random.default_rng(args.source_seed),
                          relays=args.relays)
            if not args.update_shipped:
                args.library = str(library)       # the stages train with the library just built
        t = time.perf_counter()
        pre = _stage("pretrain", out / "pretrain", args, epochs=args.pretrain_epochs)
        times["pretrain"] = pre.train_time_s
        ad = _stage("adapt", out / "adapt", args, init=out / "pretrain", epochs=args.adapt_epochs)
        times["adapt"] = ad.train_time_s
        cargs = replace_args(args, maps=args.commft_maps or args.maps)
        cf = _stage("commft", out / "commft", cargs, init=out / "adapt", epochs=args.commft_epochs)
        times["commft"] = cf.train_time_s
        if args.update_shipped or args.default_dir:
            dest = Path(args.default_dir) if args.default_dir else DEFAULT_CHECKPOINT
            meta = dict(cf.meta, pipeline="pretrain -> adapt -> commft", train_time_s_per_stage=times,
                        command="python -m arm2air_learn.train " + " ".join(sys.argv[1:] if argv is None else argv))
            save_compact_checkpoint(cf.model, dest, meta=meta)
            print(f"default checkpoint -> {dest}")
        print("training time per stage (s): " + json.dumps({k: round(v, 1) for k, v in times.items()})
              + f"; wall {time.perf_counter() - t:.1f} s")
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


def replace_args(args: argparse.Namespace, **changes) -> argparse.Namespace:
    return argparse.Namespace(**{**vars(args), **changes})


if __name__ == "__main__":
    sys.exit(main())
