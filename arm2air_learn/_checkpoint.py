"""Checkpoints of the transfer platform: ``model.safetensors`` (tensors only) and
``config.json`` (the TransferConfig, the training stage, the LoRA layout and whether it is
merged, and free-form training metadata). Nothing is pickled and nothing is unpickled.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from arm2air_opt import InputError

from ._lora import LoRALinear, inject_lora, lora_modules
from .model import TransferConfig, TransferPlatform

__all__ = ["save_checkpoint", "load_checkpoint", "read_checkpoint_info", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "arm2air-transfer-platform"
# 2: K hypotheses and the score head. A version-1 checkpoint (one output, no score head) is
# refused with a message that says so: retrain it.
_FORMAT_VERSION = 2
_WEIGHTS = "model.safetensors"
_CONFIG = "config.json"


def save_checkpoint(path_dir, model: TransferPlatform, config: TransferConfig | None = None,
                    meta: dict | None = None) -> Path:
    """Write ``path_dir/model.safetensors`` and ``path_dir/config.json``; returns the folder.

    ``config`` defaults to ``model.config`` and must equal it when given. ``meta`` is
    JSON-ready training metadata; its ``"stage"`` (e.g. ``"source"``, ``"adapted"``) is also
    written at the top level.
    """
    from safetensors.torch import save_file

    if not isinstance(model, TransferPlatform):
        raise InputError("model", type(model).__name__, "must be a TransferPlatform")
    config = model.config if config is None else config
    if config != model.config:
        raise InputError("config", config, f"differs from the model's own config {model.config}")
    meta = {} if meta is None else dict(meta)
    try:
        json.dumps(meta, allow_nan=False)
    except (TypeError, ValueError) as err:
        raise InputError("meta", meta, f"must be JSON-ready ({err})") from None
    info = {
        "format": CHECKPOINT_FORMAT,
        "format_version": _FORMAT_VERSION,
        "config": config.to_dict(),
        "stage": str(meta.get("stage", "unspecified")),
        "lora": _lora_layout(model),
        "meta": meta,
        "torch_version": torch.__version__,
    }
    folder = Path(path_dir)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {name: t.detach().cpu().contiguous() for name, t in model.state_dict().items()}
    save_file(tensors, str(folder / _WEIGHTS), metadata={"format": CHECKPOINT_FORMAT})
    (folder / _CONFIG).write_text(json.dumps(info, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    return folder


def read_checkpoint_info(path_dir) -> dict:
    """The parsed ``config.json`` of a checkpoint folder (checked for its format)."""
    path = Path(path_dir) / _CONFIG
    if not path.is_file():
        raise InputError("path_dir", str(path_dir), f"holds no {_CONFIG}")
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise InputError("config.json", str(path), f"is not valid JSON ({err.msg} at line {err.lineno})") from None
    if not isinstance(info, dict) or info.get("format") != CHECKPOINT_FORMAT:
        raise InputError("config.json", str(path), f"is not a {CHECKPOINT_FORMAT} checkpoint")
    if info.get("format_version") != _FORMAT_VERSION:
        raise InputError("format_version", info.get("format_version"),
                         f"must be {_FORMAT_VERSION} (version 1 predates the hypotheses and the score head: "
                         f"retrain with python -m arm2air_learn.train)")
    return info


def load_checkpoint(path_dir, *, device: str | torch.device = "cpu") -> TransferPlatform:
    """The model a checkpoint folder holds, in eval mode, with its adapters (merged or
    not, as saved). Training metadata: :func:`read_checkpoint_info`."""
    from safetensors.torch import load_file

    info = read_checkpoint_info(path_dir)
    config = TransferConfig.from_dict(info.get("config"))
    weights = Path(path_dir) / _WEIGHTS
    if not weights.is_file():
        raise InputError("path_dir", str(path_dir), f"holds no {_WEIGHTS}")
    model = TransferPlatform(config, seed=0)  # weights are overwritten; the seed only keeps the global RNG still
    lora = info.get("lora")
    if lora is not None:
        wrapped = inject_lora(model, int(lora["rank"]), float(lora["alpha"]), tuple(lora["targets"]),
                              float(lora.get("dropout", 0.0)))
        if sorted(wrapped) != sorted(lora["modules"]):
            raise InputError("lora.modules", lora["modules"], f"do not match the model's layers {wrapped}")
    state = load_file(str(weights), device="cpu")
    want = {name: tuple(t.shape) for name, t in model.state_dict().items()}
    got = {name: tuple(t.shape) for name, t in state.items()}
    if got != want:
        missing = sorted(set(want) - set(got))[:3]
        unexpected = sorted(set(got) - set(want))[:3]
        resized = sorted(n for n in set(want) & set(got) if want[n] != got[n])[:3]
        raise InputError("model.safetensors", str(weights), f"does not fit the config (missing {missing}, "
                         f"unexpected {unexpected}, other shapes {resized})")
    model.load_state_dict(state)
    if lora is not None and lora["merged"]:
        for module in lora_modules(model).values():
            module.merged = True  # the saved W0 already holds the update
    return model.to(device).eval()


def _lora_layout(model: TransferPlatform) -> dict | None:
    adapters = lora_modules(model)
    if not adapters:
        return None
    first: LoRALinear = next(iter(adapters.values()))
    layout = {(m.rank, m.alpha, m.merged, _dropout(m)) for m in adapters.values()}
    if len(layout) != 1:
        raise InputError("model", sorted(adapters), "mixes adapter ranks, scales or merge states")
    targets = sorted({name.rsplit(".", 1)[-1] for name in adapters})
    return {"rank": first.rank, "alpha": first.alpha, "dropout": _dropout(first), "targets": targets,
            "modules": list(adapters), "merged": first.merged}


def _dropout(module: LoRALinear) -> float:
    p = getattr(module.dropout, "p", 0.0)
    return float(p) if math.isfinite(p) else 0.0
