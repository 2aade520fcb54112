"""Low-rank adapters (Eq. lora): h = W0 u + (alpha / r) B A u with W0 frozen.

As the common adapter libraries do it: the frozen ``nn.Linear`` is wrapped, not subclassed;
A starts random (Kaiming uniform) and B at zero, so a fresh adapter changes nothing; the
update can be merged into W0 for inference and taken out again.

``nn.TransformerEncoderLayer`` has a fused inference kernel that reads ``linear1.weight``
and ``linear2.weight`` directly and would skip the adapters. :func:`inject_lora` switches
it off for every layer it touches (see :func:`use_python_path`); a wrapper deliberately has
no ``weight`` attribute, so any other direct reader fails loudly instead of silently
dropping the update.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch
from torch import nn

from arm2air_opt import InputError

__all__ = ["LoRALinear", "inject_lora", "lora_modules", "merge_lora", "unmerge_lora",
           "mark_adaptation_trainable", "count_parameters", "use_python_path",
           "FEED_FORWARD_TARGETS", "ADAPTATION_PREFIXES"]

FEED_FORWARD_TARGETS = ("linear1", "linear2")       # the FFN of nn.TransformerEncoderLayer
ADAPTATION_PREFIXES = ("query_embed", "head", "score_head")   # trained with the adapters in adaptation


class LoRALinear(nn.Module):
    """``base(u) + (alpha / rank) * B(A(dropout(u)))`` around a frozen ``nn.Linear``.

    Shapes: A is (rank, in_features), B is (out_features, rank).
    """

    def __init__(self, base: nn.Linear, rank: int, alpha: float, dropout: float = 0.0):
        super().__init__()
        if not isinstance(base, nn.Linear):
            raise InputError("base", type(base).__name__, "must be an nn.Linear")
        if isinstance(rank, bool) or not isinstance(rank, int) or rank < 1:
            raise InputError("rank", rank, "must be an integer >= 1")
        if not (isinstance(alpha, (int, float)) and math.isfinite(alpha) and alpha > 0):
            raise InputError("alpha", alpha, "must be a finite number > 0")
        if not (isinstance(dropout, (int, float)) and 0.0 <= dropout < 1.0):
            raise InputError("dropout", dropout, "must lie in [0, 1)")
        self.base = base
        self.rank = rank
        self.alpha = float(alpha)
        self.scale = self.alpha / rank
        self.merged = False
        self.lora_A = nn.Parameter(base.weight.new_empty(rank, base.in_features))    # (r, d_in)
        self.lora_B = nn.Parameter(base.weight.new_zeros(base.out_features, rank))   # (d_out, r)
        nn.init.kaiming_uniform_(self.lora_A, a=math.sqrt(5))  # nn.Linear's own init
        self.dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()
        for p in self.base.parameters():
            p.requires_grad_(False)

    @property
    def in_features(self) -> int:
        return self.base.in_features

    @property
    def out_features(self) -> int:
        return self.base.out_features

    def delta_weight(self) -> torch.Tensor:
        """(d_out, d_in) update scale * B A."""
        return self.scale * (self.lora_B @ self.lora_A)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        out = self.base(u)                                       # (..., d_out)
        if self.merged:
            return out
        low = self.dropout(u) @ self.lora_A.T                    # (..., r)
        return out + self.scale * (low @ self.lora_B.T)          # (..., d_out)

    @torch.no_grad()
    def merge(self) -> None:
        """Fold the update into W0 (forward then costs one matmul)."""
        if not self.merged:
            self.base.weight += self.delta_weight()
            self.merged = True

    @torch.no_grad()
    def unmerge(self) -> None:
        """Take the update out of W0 again."""
        if self.merged:
            self.base.weight -= self.delta_weight()
            self.merged = False

    def extra_repr(self) -> str:
        return f"rank={self.rank}, alpha={self.alpha:g}, merged={self.merged}"


def _python_path_hook(module: nn.Module, args):
    """No-op pre-hook: its presence alone turns off the fused encoder-layer kernel."""
    return None


def use_python_path(model: nn.Module) -> None:
    """Make every ``nn.TransformerEncoderLayer`` in ``model`` run its Python forward.

    The fused kernel (eval mode, no autograd) is skipped whenever a forward hook is
    attached; one no-op pre-hook per layer is registered, once.
    """
    for layer in model.modules():
        if isinstance(layer, nn.TransformerEncoderLayer) and not getattr(layer, "_python_path", False):
            layer.register_forward_pre_hook(_python_path_hook)
            layer._python_path = True


def inject_lora(model: nn.Module, rank: int, alpha: float, targets: Sequence[str] = FEED_FORWARD_TARGETS,
                dropout: float = 0.0) -> list[str]:
    """Replace every ``nn.Linear`` attribute named in ``targets`` by a :class:`LoRALinear`.

    Returns the qualified names of the wrapped layers. Their W0 is frozen; nothing else
    changes its ``requires_grad`` (see :func:`mark_adaptation_trainable`).
    """
    targets = tuple(targets)
    if not targets or not all(isinstance(t, str) for t in targets):
        raise InputError("targets", targets, "must be attribute names such as 'linear1'")
    if lora_modules(model):
        raise InputError("model", type(model).__name__, "already holds LoRA adapters")
    found = [(name, parent, attr) for name, parent in model.named_modules()
             for attr, child in parent.named_children() if attr in targets and isinstance(child, nn.Linear)]
    if not found:
        raise InputError("targets", targets, "matched no nn.Linear in the model")
    for _, parent, attr in found:
        setattr(parent, attr, LoRALinear(getattr(parent, attr), rank, alpha, dropout))
    use_python_path(model)
    return [f"{name}.{attr}" if name else attr for name, _, attr in found]


def lora_modules(model: nn.Module) -> dict[str, LoRALinear]:
    """Qualified name -> adapter, in module order."""
    return {name: m for name, m in model.named_modules() if isinstance(m, LoRALinear)}


def merge_lora(model: nn.Module) -> None:
    for m in lora_modules(model).values():
        m.merge()


def unmerge_lora(model: nn.Module) -> None:
    for m in lora_modules(model).values():
        m.unmerge()


def mark_adaptation_trainable(model: nn.Module, prefixes: Iterable[str] = ADAPTATION_PREFIXES) -> tuple[int, int]:
    """Target adaptation: only the adapters and the parameters under ``prefixes`` (by
    default the relay query embeddings and the output head) require grad.

    Returns :func:`count_parameters` afterwards.
    """
    prefixes = tuple(prefixes)
    if not lora_modules(model):
        raise InputError("model", type(model).__name__, "holds no LoRA adapters (call inject_lora first)")
    for name, p in model.named_parameters():
        leaf = name.rsplit(".", 1)[-1]
        train = leaf in ("lora_A", "lora_B") or any(name == q or name.startswith(q + ".") for q in prefixes)
        p.requires_grad_(train)
    return count_parameters(model)


def count_parameters(model: nn.Module) -> tuple[int, int]:
    """(trainable, total) parameter counts; shared tensors are counted once."""
    params = {id(p): p for p in model.parameters()}.values()
    return sum(p.numel() for p in params if p.requires_grad), sum(p.numel() for p in params)
