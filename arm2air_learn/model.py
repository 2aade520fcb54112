"""The transformer transfer platform of "Skeleton-Conditioned Relay Prediction".

Four token groups, each plus a learned type embedding:

    global scene token   MLP(scene features)              (B, 1, d)
    obstacle points      per-point MLP(xyz)               (B, P, d)   (a set: no position)
    source skeleton      MLP(p_i) + position(i)           (B, Nb+2, d), i = 0 .. N+1
    relay queries        learned q_j + position(j)        (B, Nb, d),   j = 1 .. N

Skeleton node j and relay query j share the position code j. A pre-norm self-attention
encoder mixes the concatenated tokens, and a bounded head (tanh) on the query outputs gives
normalised coordinates, mapped into the workspace and corridor by the task frame of
:mod:`arm2air_learn._features`. The head's output is an offset from the evenly spaced
start-goal chain (clamped into the box), so an untrained model proposes that chain.

Hypotheses: the head gives K chains per task (``hypotheses``), trained winner-takes-all, so
that a detour to the left and one to the right can both be proposed instead of their
average (the straight chain). A score head on the global token and the pooled query outputs
ranks them (K logits: which one lies nearest the teacher) and estimates the teacher's longest hop as a ratio to the
straight-line bound |t - g| / (N+1) (its log): the refinement's learned, uncertified
quality gate.

Masking (ablations "No Source Prior", "No PCD", and padding): masked tokens are removed
from attention through ``src_key_padding_mask``: nothing attends to them, so their values
cannot reach the relay outputs. Padding (cloud points, skeleton nodes and relay queries
beyond a task's own counts) is masked the same way, so a task's prediction does not depend
on the batch it is in. The global token and a task's own queries are never masked.

``python -m arm2air_learn.model`` prints the parameter counts of the default config.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from arm2air_opt import InputError

from ._features import GLOBAL_DIM, N_POINTS, TaskBatch, TaskFeatures, collate, to_world
from ._lora import FEED_FORWARD_TARGETS, count_parameters, inject_lora, mark_adaptation_trainable, use_python_path

__all__ = ["TransferConfig", "TransferPlatform", "Hypotheses", "output_to_world", "relay_loss", "per_task_sq",
           "hypotheses_loss"]

_TYPE_GLOBAL, _TYPE_POINT, _TYPE_SKELETON, _TYPE_QUERY = range(4)


@dataclass(frozen=True)
class TransferConfig:
    """Sizes of the platform. The defaults come close to the paper's size (about 1.38 M
    parameters); in LoRA adaptation the trainable part is rank 12 on both feed-forward linears
    of 8 layers, plus the relay queries, the head of K = ``hypotheses`` chains and the score
    head. ``python -m arm2air_learn.model`` prints both counts."""

    d_model: int = 112
    heads: int = 8
    layers: int = 8
    ff_dim: int = 512
    n_points: int = N_POINTS
    dropout: float = 0.1
    max_relays: int = 16
    scene_dim: int = GLOBAL_DIM
    lora_rank: int = 12
    lora_alpha: float = 24.0
    lora_dropout: float = 0.0
    hypotheses: int = 4

    def __post_init__(self) -> None:
        for name in ("d_model", "heads", "layers", "ff_dim", "n_points", "max_relays", "scene_dim", "lora_rank",
                     "hypotheses"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(name, value, "must be an integer >= 1")
        if self.d_model % self.heads:
            raise InputError("heads", self.heads, f"must divide d_model={self.d_model}")
        for name in ("dropout", "lora_dropout"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
                raise InputError(name, value, "must lie in [0, 1)")
        if isinstance(self.lora_alpha, bool) or not isinstance(self.lora_alpha, (int, float)) \
                or not np.isfinite(self.lora_alpha) or self.lora_alpha <= 0:
            raise InputError("lora_alpha", self.lora_alpha, "must be a finite number > 0")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TransferConfig":
        if not isinstance(data, dict):
            raise InputError("config", data, "must be a mapping")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise InputError(f"config.{unknown[0]}", data[unknown[0]], "is not a TransferConfig field")
        return cls(**data)


def _mlp(d_in: int, d: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d), nn.GELU(), nn.Linear(d, d))


class TransferPlatform(nn.Module):
    """Skeleton-conditioned relay predictor; ``forward(batch)`` -> (B, Nb, 3) world metres
    (the top-ranked hypothesis); :meth:`hypotheses` gives all K with their scores.

    ``seed`` makes the initial weights a function of the seed alone (the global torch RNG
    is left as it was); without it they come from the global RNG.
    """

    def __init__(self, config: TransferConfig | None = None, *, seed: int | None = None):
        super().__init__()
        config = TransferConfig() if config is None else config
        if not isinstance(config, TransferConfig):
            raise InputError("config", config, "must be a TransferConfig")
        self.config = config
        if seed is None:
            self._build(config)
        else:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                self._build(config)

    def _build(self, c: TransferConfig) -> None:
        d = c.d_model
        self.scene_mlp = _mlp(c.scene_dim, d)
        self.point_mlp = _mlp(3, d)
        self.skeleton_mlp = _mlp(3, d)
        self.query_embed = nn.Parameter(torch.randn(c.max_relays, d) * 0.02)   # (Nq, d)
        self.type_embed = nn.Embedding(4, d)
        self.pos_embed = nn.Embedding(c.max_relays + 2, d)                     # chain index 0..N+1
        nn.init.normal_(self.type_embed.weight, std=0.02)
        nn.init.normal_(self.pos_embed.weight, std=0.02)
        layer = nn.TransformerEncoderLayer(
            d, c.heads, c.ff_dim, c.dropout, activation="gelu", batch_first=True, norm_first=True,
        )
        self.encoder = nn.TransformerEncoder(layer, c.layers, norm=nn.LayerNorm(d), enable_nested_tensor=False)
        # One forward for training and inference: the fused inference kernel would bypass
        # LoRA wrappers on linear1/linear2 (see arm2air_learn._lora).
        use_python_path(self.encoder)
        self.head = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.Linear(d, 3 * c.hypotheses))
        # K ranking logits and the log ratio of the optimum's longest hop to the straight-line
        # bound, from the global token and the mean of the relay queries' outputs: the queries
        # carry the chain the model places (pretraining does not train the global token, so
        # through a frozen backbone it alone gives a constant estimate).
        self.score_head = nn.Sequential(nn.Linear(2 * d, d // 2), nn.GELU(), nn.Linear(d // 2, c.hypotheses + 1))
        # The head predicts an offset from the evenly spaced start-goal chain; a near-zero
        # last layer makes an untrained model propose that chain instead of a clump at the
        # box centre, so training starts from the straight-line baseline.
        nn.init.normal_(self.head[-1].weight, std=1e-2)
        nn.init.zeros_(self.head[-1].bias)

    # ------------------------------------------------------------------------- forward

    def forward(self, batch: TaskBatch, *, mask_skeleton=False, mask_points=False) -> torch.Tensor:
        """(B, Nb, 3) relay positions in metres (the top-ranked hypothesis), inside each
        task's feasible box. Padded relays (``batch.relay_valid`` False) carry values to be ignored."""
        a = self.normalised(batch, mask_skeleton=mask_skeleton, mask_points=mask_points)  # (B, Nb, 3)
        return output_to_world(a, batch)

    def normalised(self, batch: TaskBatch, *, mask_skeleton=False, mask_points=False) -> torch.Tensor:
        """(B, Nb, 3) bounded outputs in (-1, 1) of the top-ranked hypothesis."""
        out = self.hypotheses(batch, mask_skeleton=mask_skeleton, mask_points=mask_points)
        top = out.logits.argmax(1)                                              # (B,)
        return out.normalised[torch.arange(len(top), device=top.device), top]

    def hypotheses(self, batch: TaskBatch, *, mask_skeleton=False, mask_points=False) -> "Hypotheses":
        """All K hypotheses: bounded outputs (B, K, Nb, 3) in (-1, 1) before the map to the
        world, their ranking logits (B, K) and the log-ratio estimate (B,).

        ``mask_skeleton`` / ``mask_points``: a bool for the whole batch or a (B,) bool
        tensor per task; masked groups are dropped from attention.
        """
        c = self.config
        b, p, _ = batch.cloud.shape
        nb = batch.relay_valid.shape[1]
        if nb > c.max_relays:
            raise InputError("batch.n_relays", int(batch.n_relays.max()), f"exceeds max_relays={c.max_relays}")
        if p != c.n_points:
            raise InputError("batch.cloud", tuple(batch.cloud.shape), f"needs n_points={c.n_points} points per task")
        if batch.scene.shape[1] != c.scene_dim:
            raise InputError("batch.scene", tuple(batch.scene.shape), f"needs {c.scene_dim} features")
        dev = batch.scene.device
        types = self.type_embed.weight                                          # (4, d)
        pos = self.pos_embed.weight                                             # (Nq+2, d)

        g = self.scene_mlp(batch.scene)[:, None, :] + types[_TYPE_GLOBAL]       # (B, 1, d)
        pts = self.point_mlp(batch.cloud) + types[_TYPE_POINT]                  # (B, P, d)
        skel = self.skeleton_mlp(batch.skeleton) + pos[: nb + 2] + types[_TYPE_SKELETON]  # (B, Nb+2, d)
        q = self.query_embed[:nb] + pos[1 : nb + 1] + types[_TYPE_QUERY]        # (Nb, d)
        q = q.expand(b, nb, -1)                                                 # (B, Nb, d)
        tokens = torch.cat([g, pts, skel, q], dim=1)                            # (B, T, d), T = 1+P+Nb+2+Nb

        keep_pts = batch.cloud_valid & ~_per_task(mask_points, b, dev)[:, None]          # (B, P)
        keep_skel = batch.skeleton_valid & ~_per_task(mask_skeleton, b, dev)[:, None]    # (B, Nb+2)
        keep = torch.cat([
            torch.ones(b, 1, dtype=torch.bool, device=dev), keep_pts, keep_skel, batch.relay_valid,
        ], dim=1)                                                               # (B, T)
        # Without a mask where nothing is masked (a single scenario, as in propose): the mask
        # check's first call imports torch's symbolic-shapes module, slow in a fresh process.
        h = self.encoder(tokens, src_key_padding_mask=None if bool(keep.all()) else ~keep)   # (B, T, d)
        k = c.hypotheses
        offset = 2.0 * torch.tanh(self.head(h[:, -nb:]))                        # (B, Nb, 3K)
        offset = offset.view(b, nb, k, 3).transpose(1, 2)                       # (B, K, Nb, 3)
        a = torch.clamp(_straight_anchor(batch, nb)[:, None] + offset, -1.0, 1.0)  # (B, K, Nb, 3)
        q_valid = batch.relay_valid[..., None].to(h.dtype)                      # (B, Nb, 1)
        pooled = (h[:, -nb:] * q_valid).sum(1) / q_valid.sum(1).clamp(min=1.0)  # (B, d)
        score = self.score_head(torch.cat([h[:, 0], pooled], dim=-1))           # (B, K+1)
        return Hypotheses(a, score[:, :k], score[:, k])

    def world_hypotheses(self, batch: TaskBatch, **masks) -> "Hypotheses":
        """:meth:`hypotheses` with the chains mapped to world metres (B, K, Nb, 3)."""
        out = self.hypotheses(batch, **masks)
        b, k, nb, _ = out.normalised.shape
        flat = out.normalised.reshape(b, k * nb, 3)
        world = output_to_world(flat.view(b * k, nb, 3), _repeat(batch, k)).view(b, k, nb, 3)
        return Hypotheses(world, out.logits, out.log_ratio)

    @torch.no_grad()
    def predict(self, features: list[TaskFeatures], *, mask_skeleton: bool = False,
                mask_points: bool = False) -> list[np.ndarray]:
        """(N_b, 3) float64 world relays per task, clipped to the feasible box in float64."""
        was_training = self.training
        self.eval()
        try:
            batch = collate(features).to(next(self.parameters()).device)
            a = self.normalised(batch, mask_skeleton=mask_skeleton, mask_points=mask_points)
        finally:
            self.train(was_training)
        a = a.double().cpu().numpy()                                            # (B, Nb, 3)
        return [to_world(a[i, : f.n_relays], f) for i, f in enumerate(features)]

    # ---------------------------------------------------------------------- adaptation

    def add_lora(self, rank: int | None = None, alpha: float | None = None) -> list[str]:
        """Adapters on the feed-forward linears (config rank/alpha by default)."""
        c = self.config
        return inject_lora(self, c.lora_rank if rank is None else rank, c.lora_alpha if alpha is None else alpha,
                           FEED_FORWARD_TARGETS, c.lora_dropout)

    def adaptation_mode(self) -> tuple[int, int]:
        """Freeze all but adapters, relay queries and head; returns (trainable, total)."""
        return mark_adaptation_trainable(self)


class Hypotheses(NamedTuple):
    """K chains per task with their ranking logits (B, K) and the estimate (B,) of
    log(longest hop of the optimum / straight-line bound)."""

    normalised: torch.Tensor
    logits: torch.Tensor
    log_ratio: torch.Tensor


def _repeat(batch: TaskBatch, k: int) -> TaskBatch:
    """The frame tensors of ``batch`` repeated K times per task (for the map to the world)."""
    rep = {name: getattr(batch, name).repeat_interleave(k, 0) for name in
           ("origin", "rotation", "scale", "out_center", "out_half", "lo", "hi")}
    return replace(batch, **rep)


def _straight_anchor(batch: TaskBatch, nb: int) -> torch.Tensor:
    """(B, Nb, 3) output coordinates of relay j at fraction j / (N+1) of the way from the
    task's start to its goal (task frame, read from the scene token's first six features,
    which are never masked)."""
    first, last = batch.scene[:, 0:3], batch.scene[:, 3:6]                      # (B, 3) task frame
    j = torch.arange(1, nb + 1, device=first.device, dtype=first.dtype)         # (Nb,)
    frac = j[None] / (batch.n_relays[:, None].to(first.dtype) + 1.0)            # (B, Nb)
    task = first[:, None] + frac[..., None] * (last - first)[:, None]           # (B, Nb, 3)
    return (task - batch.out_center[:, None]) / batch.out_half[:, None]


def output_to_world(a: torch.Tensor, batch: TaskBatch) -> torch.Tensor:
    """(B, Nb, 3) bounded outputs -> world metres, clipped to the feasible box (torch,
    differentiable inside the box); the same map as :func:`arm2air_learn._features.to_world`."""
    task = batch.out_center[:, None] + a * batch.out_half[:, None]                    # (B, Nb, 3)
    world = batch.origin[:, None] + batch.scale[:, None, None] * (task @ batch.rotation)  # (B, Nb, 3)
    return torch.clamp(world, min=batch.lo[:, None], max=batch.hi[:, None])


def relay_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Eq. loss: per task (1/N) sum_i ||x~_i - y*_i||^2 over its valid relays, averaged
    over the batch. pred, target (B, Nb, 3); valid (B, Nb). RMSE = sqrt(loss) per task."""
    return per_task_sq(pred, target, valid).mean()                                      # ()


def per_task_sq(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(B, ...) mean squared relay distance per task; pred (B, ..., Nb, 3), target (B, Nb, 3)."""
    shape = (target.shape[0],) + (1,) * (pred.dim() - target.dim()) + target.shape[1:]
    sq = ((pred - target.view(shape)) ** 2).sum(-1) * valid.view(shape[:-1])          # (B, ..., Nb)
    return sq.sum(-1) / valid.sum(1).clamp(min=1).view(shape[:-2])


def hypotheses_loss(out: "Hypotheses", target: torch.Tensor, valid: torch.Tensor,
                    log_ratio: torch.Tensor | None = None, *, spread: float = 0.05,
                    score_weight: float = 1.0, ratio_weight: float = 100.0) -> tuple[torch.Tensor, dict]:
    """Winner-takes-all Eq. loss over K world hypotheses (B, K, Nb, 3): the nearest
    hypothesis takes the loss, the others a share ``spread`` of theirs (so that none is
    left untrained); the logits learn which one wins (cross entropy), and the ratio head
    the teacher's log ratio (squared error), where ``log_ratio`` (B,) is given (NaN: unknown).
    Returns the total and its parts (floats)."""
    per = per_task_sq(out.normalised, target, valid)                                    # (B, K)
    best = per.min(1)
    win = per.argmin(1).detach()
    relay = (best.values + spread * per.mean(1)).mean()
    score = nn.functional.cross_entropy(out.logits, win)
    total = relay + score_weight * score
    ratio = torch.zeros((), device=per.device)
    if log_ratio is not None:
        known = torch.isfinite(log_ratio)
        if known.any():
            ratio = ((out.log_ratio[known] - log_ratio[known]) ** 2).mean()
            total = total + ratio_weight * ratio
    return total, {"relay": float(best.values.mean().detach()), "score": float(score.detach()),
                   "ratio": float(ratio.detach())}


def _per_task(mask, b: int, device) -> torch.Tensor:
    if isinstance(mask, torch.Tensor):
        if mask.shape != (b,) or mask.dtype != torch.bool:
            raise InputError("mask", tuple(mask.shape), f"must be a bool tensor of shape ({b},)")
        return mask.to(device)
    return torch.full((b,), bool(mask), dtype=torch.bool, device=device)


def main() -> None:
    config = TransferConfig()
    model = TransferPlatform(config, seed=0)
    _, total = count_parameters(model)
    print(f"TransferConfig: {config}")
    print(f"total parameters: {total:,} ({total / 1e6:.3f} M)")
    model.add_lora()
    trainable, with_lora = model.adaptation_mode()
    print(f"LoRA rank {config.lora_rank} on {', '.join(FEED_FORWARD_TARGETS)} of {config.layers} layers: "
          f"{with_lora - total:,} adapter parameters")
    print(f"trainable in adaptation (adapters + relay queries + head): {trainable:,} ({trainable / 1e6:.3f} M)")


if __name__ == "__main__":
    main()
