"""Does the transfer platform read its inputs? The spread of its encoder's relay-query
outputs over maps, per checkpoint.

    python -m studies.bench_encoder_spread [CKPT ...] [--maps 16] [--split val]

For each checkpoint folder (default: the shipped one), the encoder output at the relay
queries for the first ``--maps`` maps of ``--split``, each with the library's aligned prior
and the same point-cloud seed; printed: the standard deviation over maps, averaged over
query slots and channels (a fresh network gives about 0.1; a model that ignores its inputs
gives nearly 0), and the same for the score head's log-ratio estimate beside the teachers'
spread where pipeline teachers are cached.
"""

from __future__ import annotations

import argparse

import numpy as np

import arm2air_opt as ao

__all__ = ["encoder_spread", "main"]


def encoder_spread(model, batch) -> tuple[float, np.ndarray]:
    """(mean over query slots and channels of the std over tasks of the encoder output,
    the (B,) log-ratio estimates)."""
    import torch

    seen = {}
    hook = model.encoder.register_forward_hook(lambda _m, _i, out: seen.__setitem__("h", out))
    try:
        with torch.inference_mode():
            out = model.eval().hypotheses(batch)
    finally:
        hook.remove()
    nb = batch.relay_valid.shape[1]
    return float(seen["h"][:, -nb:].std(0).mean()), out.log_ratio.double().numpy()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench_encoder_spread", description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="*", help="checkpoint folders (default: the shipped one)")
    p.add_argument("--split", choices=sorted(ao.SPLITS), default="val")
    p.add_argument("--maps", type=int, default=16)
    args = p.parse_args(argv)
    from arm2air_learn import DEFAULT_CHECKPOINT, collate, features_from_scenario, load_checkpoint, load_source_library
    from arm2air_learn import TransferPlatform, build_teachers, teacher_log_ratio

    maps = ao.split_scenarios(args.split)[: args.maps]
    library = load_source_library()
    batch = collate([features_from_scenario(s, library.query(s)[1], rng=np.random.default_rng(0)) for s in maps])
    teachers = {id(t.scenario): t for t in build_teachers(maps, "pipeline", workers=1, progress=False)}
    truth = np.array([teacher_log_ratio(teachers[id(s)]) for s in maps if id(s) in teachers])
    print(f"{len(maps)} {args.split} maps; teachers' log-ratio spread {truth.std():.4f}" if len(truth) else "")
    fresh, _ = encoder_spread(TransferPlatform(load_checkpoint(DEFAULT_CHECKPOINT).config, seed=0), batch)
    print(f"  a fresh network: encoder spread {fresh:.4f}")
    for path in args.checkpoints or [DEFAULT_CHECKPOINT]:
        spread, est = encoder_spread(load_checkpoint(path), batch)
        line = f"  {path}: encoder spread {spread:.4f}, estimate spread {est.std():.4f}"
        if len(truth) == len(maps):
            line += f", correlation with the teachers {np.corrcoef(est, truth)[0, 1]:+.2f}"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
