"""The training checkpoints that the learning studies (``fewshot``, ``ablation``) start
from, found or trained: a folder the user names must hold a checkpoint; without one, the
stage is trained into the study's ``--out`` (``OUT/train/STAGE``, ``OUT/train/STAGE-quick``
for the tiny ``--quick`` run) by ``python -m arm2air_learn.train`` with its progress
lines, once, and reused by every rerun. Nothing is written into the package data.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

from arm2air_opt import InputError

__all__ = ["FULL_TRAINING", "QUICK_TRAINING", "checkpoint_digest", "ensure_checkpoint", "has_checkpoint"]

# Arguments of ``arm2air_learn.train STAGE`` per stage: the full ones are those of the shipped
# default's pipeline (its config.json ``command``); the quick ones only make a loadable
# checkpoint in seconds.
FULL_TRAINING = {"pretrain": [], "adapt": []}
QUICK_TRAINING = {"pretrain": ["--source-n", "64", "--source-samples", "32", "--epochs", "1", "--max-steps", "2"],
                  "adapt": ["--maps", "3", "--epochs", "2", "--val-maps", "0", "--extra-pairs", "0",
                            "--cloud-draws", "1"]}
_NEEDS = {"adapt": "pretrain"}


def has_checkpoint(path) -> bool:
    return (Path(path) / "config.json").is_file() and (Path(path) / "model.safetensors").is_file()


def checkpoint_digest(path) -> str:
    """A short hash of a checkpoint's files, so that rows made from other weights never pass
    for rows of these."""
    h = hashlib.sha256()
    for name in ("config.json", "model.safetensors"):
        h.update((Path(path) / name).read_bytes())
    return h.hexdigest()[:16]


def ensure_checkpoint(stage: str, given, out_dir, *, quick: bool, workers: int = 2, option: str | None = None) -> Path:
    """The checkpoint folder of ``stage``: ``given`` (which must hold one), or the one in
    ``out_dir/train``, trained there first (with the stages it starts from) if missing."""
    if stage not in FULL_TRAINING:
        raise InputError("stage", stage, f"must be one of {sorted(FULL_TRAINING)}")
    if given is not None:
        if not has_checkpoint(given):
            raise InputError(option or f"--{stage}", str(given),
                             "holds no checkpoint (config.json and model.safetensors); leave the option out to "
                             "train it into --out, or train it with python -m arm2air_learn.train")
        return Path(given)
    dest = Path(out_dir) / "train" / (stage + ("-quick" if quick else ""))
    if has_checkpoint(dest):
        return dest
    argv = [stage, "--out", str(dest), "--workers", str(max(1, workers))]
    argv += (QUICK_TRAINING if quick else FULL_TRAINING)[stage]
    if stage in _NEEDS:
        argv += ["--init", str(ensure_checkpoint(_NEEDS[stage], None, out_dir, quick=quick, workers=workers))]
    print(f"[train] no {stage} checkpoint yet: python -m arm2air_learn.train {' '.join(argv)}",
          file=sys.stderr, flush=True)
    from arm2air_learn import train

    if train.main(argv) != 0 or not has_checkpoint(dest):
        raise RuntimeError(f"training the {stage} checkpoint into {dest} failed (see above)")
    return dest
