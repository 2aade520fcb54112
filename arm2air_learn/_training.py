"""Training stages of the transfer platform: samples, the seeded training loop, and stages.

Stages (Eq. loss: per task the mean squared relay error in world metres, ``relay_loss``,
taken winner-takes-all over the model's K hypotheses, ``hypotheses_loss``):

- ``pretrain``: source pretraining on arm skeletons, all parameters train.
- ``adapt``: target adaptation from the pretrained checkpoint with LoRA (Eq. lora) on the
  geometric teachers of the training maps; only adapters, relay queries and head train.
- ``commft``: communication fine-tuning, the same trainable set, on communication teachers.
- ``scratch`` (random init) and ``full`` (every parameter of the pretrained checkpoint):
  comparisons, all parameters train.

The source task (``source_samples``). For skeleton i, the configuration at waypoint w of
arm motion m in arm scene s:

- inputs: the arm scene as a task (:func:`task_from_boxes`): start = the base (first joint
  position), goal = the flange (last), obstacles = the scene's boxes and their surface
  point cloud, workspace = the scene bounds (the bounding box of the scene's boxes, the floor
  z = 0 and every skeleton of the motion, grown by 5 cm), corridor = the whole box height;
- source-skeleton tokens: the normalised skeleton (Eq. align's p_hat, N+2 nodes) of a
  *different* configuration, posed on this configuration's base-to-flange chord (the
  inverse of the normalisation: the chord scaled, x along it, z the vertical made
  orthogonal to it). With ``prior="other-motion"`` it is a configuration of another motion
  in another scene, drawn at random: like the library skeleton of the target domain it
  gives an arm's shape but not the answer, so the model must read the obstacles and the
  anchors to place the chain. With ``prior="same-motion"`` it is this motion's start
  configuration (waypoint 0; for waypoint 0 itself, its last), close to the answer, which
  teaches the model to carry the skeleton tokens over to the queries. ``"mixed"`` (the
  default) draws one of the two per sample. Every variant first collapses to an
  input-independent mean chain and same-motion recovers from it fastest, so pretraining must
  run well past the collapse (``python -m studies.bench_encoder_spread CKPT`` measures it);
- teacher: this configuration's skeleton resampled by arc length to N+2 nodes, its N
  interior nodes (N = ``relays``, 7 by default).

The target task (``teacher_samples``): ``task_from_scenario(scn, prior=X0)`` with X0 the
aligned skeleton that :func:`query_skeleton` picks from the source library, teacher = the
teacher relays. Each teacher also enters with gateway and target swapped (the chain read
backwards) and in its mirror image (:func:`mirrored`), and each map with ``cloud_draws``
point-cloud draws; all of these are exact symmetries of the task. Target samples also carry
the teacher's longest hop as the log ratio to the straight-line bound, for the score head.

With a validation set, the weights of the epoch with the lowest validation loss (the training
loss on the validation samples, so that the hypotheses, their ranking and the estimate all
count) are the ones kept: the checkpoint is chosen on the validation split.

Determinism: everything random comes from the settings' seed (weights, shuffling, dropout,
point clouds); on the CPU ``torch.use_deterministic_algorithms(True)`` holds during
training, so the same seed and thread count give the same weights.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from numbers import Integral, Real
from pathlib import Path

import numpy as np
import torch

import arm2air_opt as ao
from arm2air_opt import InputError

from ._align import AlignedPriorStart, normalise_skeleton, resample_polyline
from ._checkpoint import load_checkpoint, save_checkpoint
from ._features import (N_POINTS, TaskFeatures, collate, features_from_scenario, mirrored, scene_features,
                        task_from_boxes)
from ._lora import count_parameters, lora_modules, merge_lora
from ._source import SkeletonSet
from ._teachers import Teacher, swapped_teacher
from .model import TransferConfig, TransferPlatform, hypotheses_loss, per_task_sq

__all__ = ["STAGES", "TrainSettings", "Sample", "StageResult", "source_samples", "teacher_samples",
           "train_model", "task_rmse", "prepare_model", "run_stage", "write_loss_curves",
           "save_compact_checkpoint", "write_library", "pose_on_chord", "teacher_log_ratio", "validate"]

STAGES = ("pretrain", "adapt", "commft", "scratch", "full")
_BOUNDS_MARGIN_M = 0.05


@dataclass(frozen=True)
class TrainSettings:
    """One training run. ``max_steps`` (if set) stops early; ``threads`` sets torch's CPU
    threads for the run (None: leave as is)."""

    epochs: int = 10
    batch_size: int = 16
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 20
    grad_clip: float = 1.0
    seed: int = 0
    threads: int | None = None
    max_steps: int | None = None
    log_every: int = 0

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size"):
            _int(getattr(self, name), name, 1)
        for name in ("warmup_steps", "log_every"):
            _int(getattr(self, name), name, 0)
        _int(self.seed, "seed", 0)
        for name in ("threads", "max_steps"):
            if getattr(self, name) is not None:
                _int(getattr(self, name), name, 1)
        for name, lo_open in (("lr", True), ("weight_decay", False), ("grad_clip", True)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, Real) or not math.isfinite(v) or v < 0 or (lo_open and v == 0):
                raise InputError(name, v, "must be a finite number " + ("> 0" if lo_open else ">= 0"))


@dataclass(frozen=True, eq=False)
class Sample:
    """Model inputs of one task, its teacher ``target`` (N, 3) world metres and, where known,
    ``log_ratio``: log of the teacher's longest hop over the straight-line bound |t-g|/(N+1)."""

    features: TaskFeatures
    target: np.ndarray
    label: str = ""
    log_ratio: float = float("nan")


@dataclass(eq=False)
class StageResult:
    stage: str
    model: TransferPlatform
    log: list[dict]
    train_time_s: float
    trainable: int
    total: int
    checkpoint: Path | None = None
    meta: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------ samples

def pose_on_chord(p_hat, start, goal) -> np.ndarray:
    """A normalised skeleton (n, 3) posed on the chord start -> goal (the inverse of
    :func:`normalise_skeleton`): x_i = start + |d| (p_x e1 + p_y e2 + p_z e3) with e1 = d/|d|,
    e3 the vertical made orthogonal to e1 (world x for a vertical chord), e2 = e3 x e1."""
    p = np.asarray(p_hat, dtype=np.float64)
    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    d = goal - start
    span = float(np.linalg.norm(d))
    if span <= 0:
        raise InputError("goal", goal.tolist(), "coincides with start: the chord has no direction")
    e1 = d / span
    e3 = np.array([0.0, 0.0, 1.0]) - e1[2] * e1
    n3 = np.linalg.norm(e3)
    e3 = e3 / n3 if n3 > 1e-9 else np.array([1.0, 0.0, 0.0])
    e2 = np.cross(e3, e1)
    out = start + span * (p @ np.stack([e1, e2, e3]))
    out[0], out[-1] = start, goal
    return out


SOURCE_PRIORS = ("mixed", "other-motion", "same-motion")


def source_samples(data: SkeletonSet, relays: int = 7, *, rng: np.random.Generator,
                   indices=None, n_points: int = N_POINTS, prior: str = "mixed") -> list[Sample]:
    """The source task of the module docstring for skeletons ``indices`` (all by default)."""
    if prior not in SOURCE_PRIORS:
        raise InputError("prior", prior, f"must be one of {SOURCE_PRIORS}")
    prior_from = prior
    if not isinstance(data, SkeletonSet):
        raise InputError("data", type(data).__name__, "must be a SkeletonSet")
    relays = _int(relays, "relays", 1)
    if not isinstance(rng, np.random.Generator):
        raise InputError("rng", rng, "must be a numpy.random.Generator")
    indices = np.arange(len(data)) if indices is None else np.asarray(indices, dtype=np.int64)
    row = {(int(m), int(w)): i for i, (m, w) in enumerate(zip(data.motion, data.waypoint))}
    last = {}
    for (m, w) in row:
        last[m] = max(last.get(m, 0), w)
    bounds: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    out = []
    for i in indices:
        i = int(i)
        m, w, s = int(data.motion[i]), int(data.waypoint[i]), int(data.scene[i])
        same = prior_from == "same-motion" or (prior_from == "mixed" and rng.random() < 0.5)
        if same:
            other = row[(m, 0)] if w != 0 else row[(m, last[m])]
        else:
            other = int(rng.integers(len(data)))
            while int(data.motion[other]) == m and len(last) > 1:
                other = int(rng.integers(len(data)))
        skel = data.skeleton(i)
        start, goal = skel[0], skel[-1]
        if m not in bounds:
            pts = data.points[data.motion == m].reshape(-1, 3)
            blo, bhi = data.scene_boxes(s)
            allp = np.vstack([pts, blo, bhi]) if len(blo) else pts
            lo = np.minimum(allp.min(0), [np.inf, np.inf, 0.0]) - _BOUNDS_MARGIN_M
            hi = allp.max(0) + _BOUNDS_MARGIN_M
            bounds[m] = (lo, hi)
        lo, hi = bounds[m]
        try:
            prior = pose_on_chord(normalise_skeleton(data.skeleton(other), relays + 2), start, goal)
        except InputError:
            continue  # a configuration whose flange sits on its base has no chord
        prior = np.clip(prior, lo, hi)
        blo, bhi = data.scene_boxes(s)
        task = task_from_boxes(start, goal, lo, hi, lo[2], hi[2], blo, bhi, prior, rng=rng, n_points=n_points)
        target = resample_polyline(skel, relays + 2)[1:-1]
        out.append(Sample(scene_features(task, n_points), target, f"source {i}"))
    return out


def teacher_samples(teachers, library: AlignedPriorStart, *, rng: np.random.Generator, swap: bool = True,
                    mirror: bool = True, cloud_draws: int = 1, n_points: int = N_POINTS) -> list[Sample]:
    """Target-domain samples: each teacher (and, with ``swap``, its endpoint-swapped twin)
    with the library's aligned prior and ``cloud_draws`` point clouds, each also in its
    mirror image with ``mirror``."""
    if not isinstance(library, AlignedPriorStart):
        raise InputError("library", type(library).__name__, "must be an AlignedPriorStart")
    cloud_draws = _int(cloud_draws, "cloud_draws", 1)
    items: list[Teacher] = []
    for t in teachers:
        if not isinstance(t, Teacher):
            raise InputError("teachers", type(t).__name__, "must be Teachers")
        items.append(t)
        if swap:
            twin = swapped_teacher(t)
            if twin is not None:
                items.append(twin)
    out = []
    for t in items:
        prior = library.query(t.scenario)[1]
        p = t.scenario.provenance
        label = f"{p.family} {p.seed}" + (" swapped" if t.info.get("augmented") else "")
        ratio = teacher_log_ratio(t)
        for _ in range(cloud_draws):
            f = features_from_scenario(t.scenario, prior, rng=rng, n_points=n_points)
            out.append(Sample(f, np.asarray(t.relays), label, ratio))
            if mirror:
                out.append(Sample(mirrored(f), np.asarray(t.relays), label + " mirrored", ratio))
    return out


def teacher_log_ratio(teacher: Teacher) -> float:
    """log(longest hop of the teacher / straight-line bound |t - g| / (N+1))."""
    hops = np.linalg.norm(np.diff(teacher.chain, axis=0), axis=1)
    return float(np.log(hops.max() / ao.straight_line_bound(teacher.scenario)))


# ------------------------------------------------------------------------- training loop

class _Deterministic:
    """Seeded, deterministic torch for one run; restores the previous settings after."""

    def __init__(self, settings: TrainSettings):
        self.settings = settings

    def __enter__(self):
        self.prev_det = torch.are_deterministic_algorithms_enabled()
        self.prev_threads = torch.get_num_threads()
        self.fork = torch.random.fork_rng(devices=[])
        self.fork.__enter__()
        torch.manual_seed(self.settings.seed)
        torch.use_deterministic_algorithms(True, warn_only=True)
        if self.settings.threads is not None:
            torch.set_num_threads(self.settings.threads)
        return self

    def __exit__(self, *exc):
        torch.use_deterministic_algorithms(self.prev_det)
        torch.set_num_threads(self.prev_threads)
        self.fork.__exit__(*exc)
        return False


def _lr_at(step: int, total: int, s: TrainSettings) -> float:
    """Linear warm-up, then cosine decay to a tenth of the peak."""
    if step < s.warmup_steps:
        return s.lr * (step + 1) / s.warmup_steps
    frac = (step - s.warmup_steps) / max(total - s.warmup_steps, 1)
    return s.lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(frac, 1.0))))


def _eval_batches(model: TransferPlatform, samples, batch_size: int):
    """(part, batch) over ``samples`` in eval mode without grad; the model's mode is restored."""
    samples = list(samples)
    was = model.training
    model.eval()
    try:
        with torch.inference_mode():
            for k in range(0, len(samples), batch_size):
                part = samples[k:k + batch_size]
                yield part, collate([s.features for s in part], [s.target for s in part])
    finally:
        model.train(was)


def _log_ratios(part) -> torch.Tensor:
    return torch.tensor([s.log_ratio for s in part], dtype=torch.float32)


def task_rmse(model: TransferPlatform, samples, *, mask_skeleton: bool = False, mask_points: bool = False,
              batch_size: int = 64, best_of_k: bool = False) -> np.ndarray:
    """(len(samples),) per-task RMSE, metres: sqrt of Eq. loss, eval mode, no grad; of the
    top-ranked hypothesis, or with ``best_of_k`` of the hypothesis nearest the teacher."""
    masks = dict(mask_skeleton=mask_skeleton, mask_points=mask_points)
    out = []
    for _, batch in _eval_batches(model, samples, batch_size):
        if best_of_k:
            per = per_task_sq(model.world_hypotheses(batch, **masks).normalised, batch.target,
                              batch.relay_valid).min(1).values
        else:
            per = per_task_sq(model(batch, **masks), batch.target, batch.relay_valid)
        out.append(per.double().sqrt().numpy())
    return np.concatenate(out) if out else np.zeros(0)


def validate(model: TransferPlatform, samples, batch_size: int = 64) -> tuple[float, float]:
    """One pass over ``samples``: (mean per-task RMSE of the top-ranked hypothesis, m; the
    training loss: winner-takes-all relays, ranking, ratio). The loss picks the epoch to keep,
    as it scores every head the refinement uses."""
    rmse, total, weight = [], 0.0, 0
    for part, batch in _eval_batches(model, samples, batch_size):
        out = model.world_hypotheses(batch)
        top = out.normalised[torch.arange(len(part)), out.logits.argmax(1)]       # (B, Nb, 3), as forward()
        rmse.append(per_task_sq(top, batch.target, batch.relay_valid).double().sqrt().numpy())
        loss, _ = hypotheses_loss(out, batch.target, batch.relay_valid, _log_ratios(part))
        total += float(loss) * len(part)
        weight += len(part)
    return float(np.mean(np.concatenate(rmse))), total / max(weight, 1)


def train_model(model: TransferPlatform, samples, settings: TrainSettings, *, val=None, progress: bool = True,
                tag: str = "train") -> list[dict]:
    """Train the parameters of ``model`` that require grad on ``samples`` (Eq. loss).

    Returns one row per epoch: epoch, step, train_loss (mean over the epoch's batches of
    the winner's Eq. loss, m^2), train_rmse (its square root, m), val_rmse (mean per-task
    top-1 RMSE on ``val``, m, or NaN), val_loss (the training loss on ``val``: every head's
    part), lr, elapsed_s. With ``val``, the model ends with the weights of the epoch of the
    lowest val_loss (``best`` True in that row).
    """
    samples = list(samples)
    if not samples:
        raise InputError("samples", 0, "needs at least one training sample")
    params = [p for p in model.parameters() if p.requires_grad]
    if not params:
        raise InputError("model", type(model).__name__, "has no trainable parameters")
    s = settings
    per_epoch = math.ceil(len(samples) / s.batch_size)
    total = per_epoch * s.epochs if s.max_steps is None else min(per_epoch * s.epochs, s.max_steps)
    log: list[dict] = []
    best_val, best_state = math.inf, None
    t0 = time.perf_counter()
    with _Deterministic(s):
        rng = np.random.default_rng(s.seed)
        opt = torch.optim.AdamW(params, lr=s.lr, weight_decay=s.weight_decay)
        step = 0
        model.train()
        for epoch in range(1, s.epochs + 1):
            order = rng.permutation(len(samples))
            losses = []
            for k in range(0, len(order), s.batch_size):
                if step >= total:
                    break
                part = [samples[j] for j in order[k:k + s.batch_size]]
                batch = collate([p.features for p in part], [p.target for p in part])
                for group in opt.param_groups:
                    group["lr"] = _lr_at(step, total, s)
                loss, parts = hypotheses_loss(model.world_hypotheses(batch), batch.target, batch.relay_valid,
                                              _log_ratios(part))
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(params, s.grad_clip)
                opt.step()
                losses.append(parts["relay"])
                step += 1
                if progress and s.log_every and step % s.log_every == 0:
                    print(f"[{tag}] step {step}/{total} loss {losses[-1]:.4f} m^2 "
                          f"({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
            if not losses:
                break
            val_rmse, val_loss = validate(model, val) if val else (float("nan"), float("nan"))
            row = {"epoch": epoch, "step": step, "train_loss": float(np.mean(losses)),
                   "train_rmse": float(np.sqrt(np.mean(losses))), "val_rmse": val_rmse,
                   "lr": _lr_at(max(step - 1, 0), total, s), "elapsed_s": time.perf_counter() - t0,
                   "val_loss": val_loss, "best": False}
            if val and val_loss < best_val:
                best_val = val_loss
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                for r in log:
                    r["best"] = False
                row["best"] = True
            log.append(row)
            if progress:
                print(f"[{tag}] epoch {epoch}/{s.epochs} step {step}/{total} loss {row['train_loss']:.4f} m^2 "
                      f"(rmse {row['train_rmse']:.3f} m) val rmse {val_rmse:.3f} m  {row['elapsed_s']:.1f} s",
                      file=sys.stderr, flush=True)
            if step >= total:
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    return log


# ------------------------------------------------------------------------------ stages

def prepare_model(stage: str, *, init=None, config: TransferConfig | None = None, seed: int = 0) -> TransferPlatform:
    """The model a stage starts from, with its trainable set marked.

    ``init``: a checkpoint folder or a TransferPlatform (required by adapt, commft and
    full; ignored by pretrain and scratch, which start from ``TransferPlatform(config,
    seed=seed)``).
    """
    if stage not in STAGES:
        raise InputError("stage", stage, f"must be one of {STAGES}")
    if stage in ("pretrain", "scratch"):
        model = TransferPlatform(config, seed=seed)
        for p in model.parameters():
            p.requires_grad_(True)
        return model
    if init is None:
        raise InputError("init", None, f"stage {stage!r} needs an initial checkpoint")
    model = init if isinstance(init, TransferPlatform) else load_checkpoint(init)
    if stage == "full":
        if lora_modules(model):
            raise InputError("init", str(init), "full fine-tuning starts from a checkpoint without adapters")
        for p in model.parameters():
            p.requires_grad_(True)
        return model
    if not lora_modules(model):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)  # the adapters' A from the seed alone
            model.add_lora()
    elif any(m.merged for m in lora_modules(model).values()):
        raise InputError("init", str(init), "holds merged adapters; adapt from an unmerged checkpoint")
    model.adaptation_mode()
    return model


def run_stage(stage: str, samples, settings: TrainSettings, *, init=None, config: TransferConfig | None = None,
              val=None, out_dir=None, progress: bool = True, meta: dict | None = None) -> StageResult:
    """Prepare the stage's model, train it, and (with ``out_dir``) write its checkpoint
    and loss curves (``loss.csv``, ``loss.png``)."""
    model = prepare_model(stage, init=init, config=config, seed=settings.seed)
    trainable, total = count_parameters(model)
    if progress:
        print(f"[{stage}] {len(samples)} samples, trainable {trainable:,} of {total:,} parameters",
              file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    log = train_model(model, samples, settings, val=val, progress=progress, tag=stage)
    elapsed = time.perf_counter() - t0
    info = {"stage": stage, "settings": asdict(settings), "samples": len(samples), "trainable": trainable,
            "total": total, "train_time_s": round(elapsed, 2),
            "final_train_loss": log[-1]["train_loss"] if log else None,
            "init": str(init) if isinstance(init, (str, Path)) else None, **(meta or {})}
    if log and math.isfinite(log[-1]["val_rmse"]):
        info["final_val_rmse"] = log[-1]["val_rmse"]
        kept = next(r for r in log if r.get("best"))
        info.update(kept_epoch=kept["epoch"], kept_val_rmse=kept["val_rmse"])
    res = StageResult(stage, model, log, elapsed, trainable, total, meta=info)
    if out_dir is not None:
        out = Path(out_dir)
        res.checkpoint = save_checkpoint(out, model, meta=info)
        write_loss_curves(log, out, title=stage)
    return res


def write_loss_curves(log: list[dict], out_dir, title: str = "") -> tuple[Path, Path | None]:
    """``loss.csv`` (one row per epoch) and ``loss.png`` (train and val RMSE, m)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "loss.csv"
    cols = ["epoch", "step", "train_loss", "train_rmse", "val_rmse", "val_loss", "lr", "elapsed_s"]
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, cols)
        w.writeheader()
        for row in log:
            w.writerow({k: row[k] for k in cols})
    if not log:
        return path, None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ep = [r["epoch"] for r in log]
    ax.plot(ep, [r["train_rmse"] for r in log], label="train RMSE (best of K)")
    if any(math.isfinite(r["val_rmse"]) for r in log):
        ax.plot(ep, [r["val_rmse"] for r in log], label="val RMSE (top-ranked)")
    ax.set_xlabel("epoch")
    ax.set_ylabel("RMSE (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    png = out / "loss.png"
    fig.savefig(png, dpi=120)
    plt.close(fig)
    return path, png


def save_compact_checkpoint(model: TransferPlatform, out_dir, meta: dict | None = None,
                            dtype: torch.dtype = torch.float16) -> Path:
    """A shipping copy: adapters merged into W0 and weights stored as ``dtype`` (loaded
    back into float32 by :func:`load_checkpoint`). The model passed in is left as it was."""
    import copy

    clone = copy.deepcopy(model).cpu()
    merge_lora(clone)
    clone = clone.to(dtype)
    return save_checkpoint(out_dir, clone, meta=dict(meta or {}, weights_dtype=str(dtype).replace("torch.", "")))


def write_library(data: SkeletonSet, path, n: int = 256, *, rng: np.random.Generator, relays: int = 7) -> Path:
    """A small source library for :func:`query_skeleton` at inference: ``n`` skeletons of
    ``data`` spread by farthest-point sampling over their normalised shapes (N+2 nodes,
    ``relays`` = N; the first drawn by ``rng``), so that near-duplicate waypoints of one
    motion do not crowd it. Saved as .npz (``points`` (n, K, 3) m, ``n_nodes`` (n,),
    ``index`` (n,) rows of ``data``); no pickle."""
    from ._align import normalise_many

    n = min(_int(n, "n", 1), len(data))
    shape = normalise_many(data.points, data.n_nodes, _int(relays, "relays", 1) + 2).reshape(len(data), -1)
    chosen = [int(rng.integers(len(data)))]
    dist = np.linalg.norm(shape - shape[chosen[0]], axis=1)
    for _ in range(n - 1):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(shape - shape[chosen[-1]], axis=1))
    pick = np.sort(np.array(chosen))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, points=data.points[pick].astype(np.float32), n_nodes=data.n_nodes[pick].astype(np.int16),
                        index=pick.astype(np.int32))
    return path


def _int(value, field: str, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral) or int(value) < minimum:
        raise InputError(field, value, f"must be an integer >= {minimum}")
    return int(value)
