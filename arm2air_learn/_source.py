"""The source-domain skeleton dataset: arm motions planned in procedural scenes, as skeletons.

A :class:`SkeletonSource` is anything with a ``name`` and ``skeletons(n, rng)``; the default
:class:`PlannedArmSource` plans motions of the shipped arms (OMPL, :mod:`._motion`) in
random scenes (:mod:`._arm_scenes`) and turns every waypoint into a skeleton by forward
kinematics (pytorch-kinematics). A learned policy (e.g. Neural MP) can replace it as long as
it returns a :class:`SkeletonSet`.

Determinism: motion i draws everything (arm, scene, start, goal, OMPL seed) from
``SeedSequence(seed, spawn_key=(i,))``, and the kept motions are the first successful ones
in index order, so the arrays depend on the seed alone, not on the number of workers.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from arm2air_opt import InputError

from ._arm_scenes import SCENE_KINDS, generate_arm_scene
from ._arms import ARMS, load_arm
from ._motion import PLANNERS, plan_scene_motion

__all__ = ["SkeletonSet", "SkeletonSource", "PlannedArmSource", "build_source_dataset", "default_cache_dir"]

FORMAT_VERSION = 1
# Bumped whenever scene generation or planning changes what a seed produces, so that an
# older cache entry is never taken for the current dataset.
GENERATOR_VERSION = 2
_INT_FIELDS = ("n_nodes", "arm", "scene", "motion", "waypoint", "scene_n_boxes", "scene_kind")
_FLOAT_FIELDS = ("points", "q", "scene_lo", "scene_hi")


def _positive_int(value: object, field: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise InputError(field, value, "must be a positive integer")
    return int(value)


@dataclass(frozen=True, eq=False)
class SkeletonSet:
    """M skeletons of K_max points each, with where they come from.

    ``points`` (M, K, 3) float64 joint positions [m], base to flange; an arm with fewer
    points is padded with its flange repeated and ``n_nodes`` (M,) gives its own count.
    ``arm`` (M,) indexes ``arm_names``; ``q`` (M, n_max) the joint angles [rad] (zero-padded).
    ``scene`` (M,) indexes the stored scenes: ``scene_lo``/``scene_hi`` (S, B_max, 3) boxes
    [m], of which the first ``scene_n_boxes`` (S,) are real, of kind ``scene_kind`` (S,)
    (index into ``scene_kinds``); the floor is the plane z = 0. ``motion`` (M,) numbers the
    motions 0.., ``waypoint`` (M,) the position along the motion. ``config`` and ``stats``
    (JSON-able) say how the set was made.
    """

    points: np.ndarray
    n_nodes: np.ndarray
    arm: np.ndarray
    arm_names: tuple[str, ...]
    q: np.ndarray
    scene: np.ndarray
    scene_lo: np.ndarray
    scene_hi: np.ndarray
    scene_n_boxes: np.ndarray
    scene_kind: np.ndarray
    scene_kinds: tuple[str, ...]
    motion: np.ndarray
    waypoint: np.ndarray
    config: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        vals = {}
        for name in _FLOAT_FIELDS:
            vals[name] = np.asarray(getattr(self, name), dtype=np.float64)
        for name in _INT_FIELDS:
            vals[name] = np.asarray(getattr(self, name), dtype=np.int64)
        pts = vals["points"]
        if pts.ndim != 3 or pts.shape[2] != 3:
            raise InputError("points", pts.shape, "must have shape (M, K, 3)")
        m, k = pts.shape[:2]
        for name in ("n_nodes", "arm", "scene", "motion", "waypoint"):
            if vals[name].shape != (m,):
                raise InputError(name, vals[name].shape, f"must have shape ({m},)")
        if vals["q"].ndim != 2 or vals["q"].shape[0] != m:
            raise InputError("q", vals["q"].shape, f"must have shape ({m}, n)")
        s = vals["scene_n_boxes"].shape[0]
        for name in ("scene_lo", "scene_hi"):
            if vals[name].ndim != 3 or vals[name].shape[0] != s or vals[name].shape[2] != 3:
                raise InputError(name, vals[name].shape, f"must have shape ({s}, B, 3)")
        if vals["scene_kind"].shape != (s,):
            raise InputError("scene_kind", vals["scene_kind"].shape, f"must have shape ({s},)")
        arm_names, scene_kinds = tuple(self.arm_names), tuple(self.scene_kinds)
        checks = (("n_nodes", 2, k), ("arm", 0, len(arm_names) - 1), ("scene", 0, s - 1),
                  ("scene_kind", 0, len(scene_kinds) - 1), ("scene_n_boxes", 0, vals["scene_lo"].shape[1]))
        for name, lo, hi in checks:
            if vals[name].size and (vals[name].min() < lo or vals[name].max() > hi):
                raise InputError(name, vals[name], f"must lie in [{lo}, {hi}]")
        for name in _FLOAT_FIELDS:
            if not np.all(np.isfinite(vals[name])):
                raise InputError(name, "...", "must be finite")
        for name, value in vals.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "arm_names", arm_names)
        object.__setattr__(self, "scene_kinds", scene_kinds)
        object.__setattr__(self, "config", dict(self.config))
        object.__setattr__(self, "stats", dict(self.stats))

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def skeleton(self, i: int) -> np.ndarray:
        """(n_nodes[i], 3) skeleton i without padding."""
        return self.points[i, : self.n_nodes[i]]

    def scene_boxes(self, s: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (B_s, 3), the boxes of stored scene s."""
        b = self.scene_n_boxes[s]
        return self.scene_lo[s, :b], self.scene_hi[s, :b]

    def arrays(self) -> dict[str, np.ndarray]:
        out = {name: getattr(self, name) for name in _FLOAT_FIELDS + _INT_FIELDS}
        out["arm_names"] = np.array(self.arm_names, dtype=str)
        out["scene_kinds"] = np.array(self.scene_kinds, dtype=str)
        return out

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz, no pickled objects) and its JSON sidecar (config, stats)."""
        path = Path(path).with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.stem + ".tmp.npz")
        np.savez_compressed(tmp, **self.arrays())
        sidecar = {"format": FORMAT_VERSION, "config": self.config, "stats": self.stats}
        path.with_suffix(".json").write_text(json.dumps(sidecar, indent=2, sort_keys=True), encoding="utf-8")
        os.replace(tmp, path)  # the npz appears last, whole: a reader never sees half a file
        return path

    @classmethod
    def load(cls, path: str | Path) -> "SkeletonSet":
        path = Path(path).with_suffix(".npz")
        if not path.is_file():
            raise InputError("path", str(path), "no such skeleton file")
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
        side = path.with_suffix(".json")
        meta = json.loads(side.read_text(encoding="utf-8")) if side.is_file() else {}
        names = arrays.pop("arm_names").tolist()
        kinds = arrays.pop("scene_kinds").tolist()
        return cls(arm_names=tuple(names), scene_kinds=tuple(kinds), config=meta.get("config", {}),
                   stats=meta.get("stats", {}), **arrays)

    def equal_arrays(self, other: "SkeletonSet") -> bool:
        """Whether every array and name list is identical (config and stats aside)."""
        a, b = self.arrays(), other.arrays()
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


@runtime_checkable
class SkeletonSource(Protocol):
    """Anything that makes source skeletons: a planner over arm scenes, a learned policy."""

    name: str

    def skeletons(self, n: int, rng: np.random.Generator) -> SkeletonSet: ...


@dataclass(frozen=True)
class PlannedArmSource:
    """Skeletons of arm motions planned by OMPL in procedural scenes.

    Each motion picks an arm from ``arms`` and a scene kind from ``scene_kinds`` uniformly,
    draws a scene, a start and a goal in two different regions, plans with ``planner`` and
    keeps ``waypoints`` states. ``time_limit_s`` and ``max_checks`` bound one query (see
    :func:`plan_motion`). ``workers`` processes plan in parallel (results do not depend on it).
    """

    arms: tuple[str, ...] = ("panda", "ur5")
    scene_kinds: tuple[str, ...] = SCENE_KINDS
    planner: str = "rrtconnect"
    waypoints: int = 25
    time_limit_s: float = 20.0
    max_checks: int = 100_000
    resolution: float = 0.04
    recheck_resolution: float = 0.005
    workers: int = 1
    progress: bool = False
    name: str = "planned_arm"

    def __post_init__(self) -> None:
        arms = tuple(self.arms) if not isinstance(self.arms, str) else (self.arms,)
        if not arms:
            raise InputError("arms", self.arms, "needs at least one arm")
        for i, a in enumerate(arms):
            if a not in ARMS:
                raise InputError(f"arms[{i}]", a, f"unknown arm; known arms are {sorted(ARMS)}")
        kinds = tuple(self.scene_kinds) if not isinstance(self.scene_kinds, str) else (self.scene_kinds,)
        if not kinds:
            raise InputError("scene_kinds", self.scene_kinds, "needs at least one kind")
        for i, k in enumerate(kinds):
            if k not in SCENE_KINDS:
                raise InputError(f"scene_kinds[{i}]", k, f"must be one of {SCENE_KINDS}")
        if self.planner not in PLANNERS:
            raise InputError("planner", self.planner, f"must be one of {PLANNERS}")
        if isinstance(self.waypoints, bool) or not isinstance(self.waypoints, int) or self.waypoints < 2:
            raise InputError("waypoints", self.waypoints, "must be an integer >= 2")
        _positive_int(self.max_checks, "max_checks")
        _positive_int(self.workers, "workers")
        for name in ("time_limit_s", "resolution", "recheck_resolution"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise InputError(name, value, "must be > 0")
        object.__setattr__(self, "arms", arms)
        object.__setattr__(self, "scene_kinds", kinds)

    def config(self, n: int, seed: int) -> dict:
        """Everything the arrays depend on (JSON-able); ``workers``/``progress`` are left out."""
        out = asdict(self)
        out.pop("workers"), out.pop("progress")
        out.update(arms=list(self.arms), scene_kinds=list(self.scene_kinds), source=out.pop("name"),
                   n_skeletons=int(n), seed=int(seed), format=FORMAT_VERSION,
                   generator=GENERATOR_VERSION)
        return out

    def skeletons(self, n: int, rng: np.random.Generator) -> SkeletonSet:
        """``n`` skeletons; their seed is one draw from ``rng``."""
        if not isinstance(rng, np.random.Generator):
            raise InputError("rng", rng, "must be a numpy.random.Generator")
        return self.generate(n, int(rng.integers(0, 2**63 - 1)))

    def generate(self, n: int, seed: int) -> SkeletonSet:
        """``n`` skeletons from ``seed`` (>= 0): the same seed gives the same arrays."""
        n = _positive_int(n, "n")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError("seed", seed, "must be an integer >= 0")
        t0 = time.perf_counter()
        needed = math.ceil(n / self.waypoints)
        params = self.config(n, seed)
        kept, statuses, attempted = [], {}, 0
        limit = 20 * needed + 20  # give up (with a report) rather than loop forever
        report = _Progress(needed, self.progress, t0)
        pool = None
        if self.workers > 1:
            # fork where the platform has it: workers run numpy and OMPL only (never torch),
            # and unlike spawn it needs no importable __main__ (scripts on stdin, notebooks)
            methods = multiprocessing.get_all_start_methods()
            pool = multiprocessing.get_context("fork" if "fork" in methods else "spawn").Pool(self.workers)
        try:
            while len(kept) < needed and attempted < limit:
                missing = needed - len(kept)
                rate = len(kept) / attempted if attempted else 0.8
                size = min(limit - attempted, max(2 * self.workers, math.ceil(missing / max(rate, 0.1) * 1.1)))
                jobs = [(params, int(seed), attempted + j) for j in range(size)]
                results = pool.imap(_plan_one, jobs, chunksize=1) if pool else map(_plan_one, jobs)
                for res in results:  # in index order whatever the pool did first
                    attempted += 1
                    statuses[res["status"]] = statuses.get(res["status"], 0) + 1
                    if res["status"] == "ok" and len(kept) < needed:
                        kept.append(res)
                    report.update(len(kept), attempted)
                    if len(kept) >= needed:
                        break
        finally:
            if pool is not None:
                pool.terminate()
                pool.join()
        if len(kept) < needed:
            raise RuntimeError(f"only {len(kept)} of {needed} motions planned in {attempted} attempts: {statuses}")
        out = _assemble(kept, n, self)
        elapsed = time.perf_counter() - t0
        per_arm = {a: int(np.sum(out.arm == i)) for i, a in enumerate(out.arm_names)}
        stats = {
            "generation_time_s": round(elapsed, 3), "workers": self.workers,
            "motions_attempted": attempted, "motions_planned": statuses.get("ok", 0),
            "motions_failed": attempted - statuses.get("ok", 0), "motions_kept": len(kept),
            "outcomes": dict(sorted(statuses.items())), "skeletons": len(out), "per_arm_skeletons": per_arm,
            "plan_time_s_mean": round(float(np.mean([r["plan_time_s"] for r in kept])), 4),
            "versions": _versions(),
        }
        return SkeletonSet(**{**out.__dict__, "config": params, "stats": stats})


class _Progress:
    """Prints a line to stderr each time another 5 % of the motions is planned."""

    def __init__(self, total: int, enabled: bool, t0: float):
        self.total, self.enabled, self.t0, self.next = total, enabled, t0, 0.05

    def update(self, done: int, attempted: int) -> None:
        if self.enabled and done / self.total >= self.next - 1e-12:
            print(f"[source] {100 * done / self.total:5.1f}%  {done}/{self.total} motions planned, "
                  f"{attempted - done} failed, {time.perf_counter() - self.t0:7.1f} s",
                  file=sys.stderr, flush=True)
            while done / self.total >= self.next - 1e-12:
                self.next += 0.05


def _plan_one(job: tuple[dict, int, int]) -> dict:
    """Motion ``index`` of the dataset with ``seed``: all its randomness from one stream."""
    params, seed, index = job
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))
    arm_i = int(rng.integers(len(params["arms"])))
    kind_i = int(rng.integers(len(params["scene_kinds"])))
    arm = load_arm(params["arms"][arm_i])
    scene = generate_arm_scene(params["scene_kinds"][kind_i], rng)
    res = plan_scene_motion(arm, scene, rng, planner=params["planner"], waypoints=params["waypoints"],
                            time_limit_s=params["time_limit_s"], max_checks=params["max_checks"],
                            resolution=params["resolution"], recheck_resolution=params["recheck_resolution"])
    return {"index": index, "status": res.status, "arm": arm_i, "kind": kind_i, "path": res.path,
            "lo": np.array(scene.lo), "hi": np.array(scene.hi), "plan_time_s": res.plan_time_s}


def _assemble(kept: list[dict], n: int, src: PlannedArmSource) -> SkeletonSet:
    """Stack kept motions (in order) into a SkeletonSet of exactly n skeletons."""
    from ._kinematics import joint_positions

    arms = [load_arm(a) for a in src.arms]
    k_max = max(a.n_nodes for a in arms)
    n_max = max(a.dof for a in arms)
    b_max = max(len(r["lo"]) for r in kept)
    w = src.waypoints
    m = len(kept) * w
    points, q = np.zeros((m, k_max, 3)), np.zeros((m, n_max))
    arm_idx = np.repeat([r["arm"] for r in kept], w)
    for i, arm in enumerate(arms):
        rows = np.nonzero(arm_idx == i)[0]
        if rows.size == 0:
            continue
        qi = np.concatenate([r["path"] for r in kept if r["arm"] == i])
        p = joint_positions(arm, qi)  # (rows, K_arm, 3), pytorch-kinematics in float64
        points[rows, : arm.n_nodes] = p
        points[rows, arm.n_nodes:] = p[:, -1:]  # pad with the flange
        q[rows, : arm.dof] = qi
    n_nodes = np.array([arms[a].n_nodes for a in arm_idx])
    lo, hi = np.zeros((len(kept), b_max, 3)), np.zeros((len(kept), b_max, 3))
    for s, r in enumerate(kept):
        lo[s, : len(r["lo"])], hi[s, : len(r["hi"])] = r["lo"], r["hi"]
    motion = np.repeat(np.arange(len(kept)), w)
    return SkeletonSet(
        points=points[:n], n_nodes=n_nodes[:n], arm=arm_idx[:n], arm_names=tuple(src.arms), q=q[:n],
        scene=motion[:n], scene_lo=lo, scene_hi=hi, scene_n_boxes=[len(r["lo"]) for r in kept],
        scene_kind=[r["kind"] for r in kept], scene_kinds=tuple(src.scene_kinds), motion=motion[:n],
        waypoint=np.tile(np.arange(w), len(kept))[:n],
    )


def _versions() -> dict:
    from importlib import metadata

    out = {}
    for pkg in ("numpy", "ompl", "torch", "pytorch-kinematics"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def default_cache_dir() -> Path:
    """``$ARM2AIR_CACHE`` or ``~/.cache/arm2air``."""
    env = os.environ.get("ARM2AIR_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "arm2air"


def build_source_dataset(n_skeletons: int = 10000, seed: int = 0, cache_dir: str | Path | None = None,
                         workers: int = 2, *, source: PlannedArmSource | None = None,
                         progress: bool = True) -> SkeletonSet:
    """The source skeleton dataset for ``seed``, generated once and then read from the cache.

    The file is ``<cache_dir>/source_<hash of the config>.npz`` (+ ``.json``); a second call
    with the same configuration loads it instead of planning again.
    """
    n_skeletons = _positive_int(n_skeletons, "n_skeletons")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError("seed", seed, "must be an integer >= 0")
    workers = _positive_int(workers, "workers")
    if source is None:
        source = PlannedArmSource()
    if not isinstance(source, PlannedArmSource):
        raise InputError("source", source, "must be a PlannedArmSource")
    source = PlannedArmSource(**{**source.__dict__, "workers": workers, "progress": progress})
    config = source.config(n_skeletons, int(seed))
    key = hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]
    path = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = path / f"source_{config['source']}_{key}.npz"
    if path.is_file():
        try:
            cached = SkeletonSet.load(path)
            if cached.config == config:
                return cached
        except (OSError, ValueError, KeyError):
            pass  # an unreadable cache entry is rebuilt
    data = source.generate(n_skeletons, int(seed))
    data.save(path)
    return data
