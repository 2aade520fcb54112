"""The learned warm start: Algorithm 1, lines 5-6, behind ``propose(scenario) -> (N, 3)``.

``TransformerWarmStart.propose`` queries the source library for the skeleton that suits
the city (:func:`query_skeleton`), aligns it (Eq. align), and lets the transfer platform
predict the relays conditioned on that prior; the head maps them into the workspace and
the altitude corridor. The point cloud is drawn with a fixed seed, so a scenario always
gets the same proposal.

The shipped default (``arm2air_learn/data/checkpoints/default``) and the shipped source
library (``arm2air_learn/data/source_library.npz``, 256 skeletons of the source dataset spread
by farthest-point sampling over their shapes) make the warm start work on a fresh clone without generating any data.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

import arm2air_opt as ao
from arm2air_opt import InputError

from ._align import AlignedPriorStart
from ._checkpoint import load_checkpoint
from ._features import features_from_scenario, collate, to_world
from .model import TransferPlatform

__all__ = ["TransformerWarmStart", "DEFAULT_CHECKPOINT", "SOURCE_LIBRARY", "load_source_library"]

_DATA = Path(__file__).resolve().parent / "data"
DEFAULT_CHECKPOINT = _DATA / "checkpoints" / "default"
SOURCE_LIBRARY = _DATA / "source_library.npz"
_DEFAULT_CACHE: dict[str, "TransformerWarmStart"] = {}
_LIBRARY_CACHE: dict[str, AlignedPriorStart] = {}
_LOAD_LOCK = threading.RLock()      # threads that ask for the shipped model at once load it once
# Map-dependent inputs (prior, point cloud) of the most recent scenarios, by identity: a
# study or a solver that asks about one scenario several times pays for them once.
_MEMO_SIZE = 64


def load_source_library(path=None) -> AlignedPriorStart:
    """The skeleton library (``points`` (M, K, 3) m, ``n_nodes`` (M,)) as an
    :class:`AlignedPriorStart`; the shipped one is loaded once and shared."""
    path = Path(SOURCE_LIBRARY if path is None else path).resolve()
    key = str(path)
    with _LOAD_LOCK:
        if key not in _LIBRARY_CACHE:
            if not path.is_file():
                raise InputError("library", str(path), "no such skeleton library (.npz)")
            with np.load(path, allow_pickle=False) as data:
                points = data["points"].astype(np.float64)
                n_nodes = data["n_nodes"].astype(np.int64)
            _LIBRARY_CACHE[key] = AlignedPriorStart(points, n_nodes)
        return _LIBRARY_CACHE[key]


_THREADS_LOCK = threading.Lock()
_one_thread_users = 0               # calls inside _one_thread now, in every thread
_default_threads: int | None = None  # torch's setting when the first call of the process came in


@contextmanager
def _one_thread():
    """One torch thread for a single small forward pass, which more threads only slow down on a
    loaded machine (``python -m studies.bench_warmstart`` times the call). torch keeps the
    setting per thread (OpenMP) and a process default that threads started later take up, and
    ``set_num_threads`` writes both: so each call sets its own thread to 1 (the same numbers in
    any thread), and whenever the last call in flight leaves, the default goes back to what the
    process's first call found (a thread started meanwhile, which took up 1, cannot pass that on)."""
    global _one_thread_users, _default_threads
    own = torch.get_num_threads()
    with _THREADS_LOCK:
        if _default_threads is None:
            _default_threads = own
        _one_thread_users += 1
        torch.set_num_threads(1)
    try:
        yield
    finally:
        with _THREADS_LOCK:
            _one_thread_users -= 1
            torch.set_num_threads(_default_threads if _one_thread_users == 0 else own)


class TransformerWarmStart:
    """Skeleton-conditioned relay prediction as a warm start for :func:`arm2air_opt.solve`.

    ``model``: a :class:`TransferPlatform`; ``library``: an :class:`AlignedPriorStart`
    (default: the shipped library); ``cloud_seed``: the point-cloud seed of every proposal.
    """

    name = "transformer"

    def __init__(self, model: TransferPlatform, library: AlignedPriorStart | None = None, *, cloud_seed: int = 0):
        if not isinstance(model, TransferPlatform):
            raise InputError("model", type(model).__name__, "must be a TransferPlatform")
        if library is not None and not isinstance(library, AlignedPriorStart):
            raise InputError("library", type(library).__name__, "must be an AlignedPriorStart")
        self.model = model.eval()
        self.library = load_source_library() if library is None else library
        self.cloud_seed = int(cloud_seed)
        self._memo: OrderedDict[int, tuple] = OrderedDict()
        self._memo_lock = threading.Lock()     # the provider is shared by every thread that solves

    @classmethod
    def from_checkpoint(cls, path=None, *, library=None) -> "TransformerWarmStart":
        """Load a checkpoint folder (None: the shipped default, loaded once and cached;
        the cached provider is shared, as its model is only read)."""
        if path is None and library is None:
            key = str(DEFAULT_CHECKPOINT)
            with _LOAD_LOCK:
                if key not in _DEFAULT_CACHE:
                    _DEFAULT_CACHE[key] = cls(load_checkpoint(DEFAULT_CHECKPOINT))
                return _DEFAULT_CACHE[key]
        lib = library if isinstance(library, AlignedPriorStart) or library is None else load_source_library(library)
        return cls(load_checkpoint(DEFAULT_CHECKPOINT if path is None else path), lib)

    def prior(self, scenario: ao.Scenario) -> np.ndarray:
        """(N+2, 3) aligned source chain X0 of the library's best skeleton."""
        return self.library.query(scenario)[1]

    def predict(self, scenario: ao.Scenario, prior=None, *, mask_skeleton: bool = False,
                mask_points: bool = False) -> np.ndarray:
        """(N, 3) relays of the top-ranked hypothesis, metres, inside the workspace and the corridor."""
        feats = self._checked_features(scenario, prior)
        with torch.inference_mode(), _one_thread():
            a = self.model.normalised(collate([feats]), mask_skeleton=mask_skeleton, mask_points=mask_points)
        return to_world(a[0].double().numpy(), feats)

    def proposals(self, scenario: ao.Scenario, prior=None) -> ao.Proposals:
        """Every hypothesis of the model, best ranked first, and the model's estimate of the
        optimal chain's longest hop (learned: not a bound)."""
        feats = self._checked_features(scenario, prior)
        with torch.inference_mode(), _one_thread():
            out = self.model.hypotheses(collate([feats]))
        logits = out.logits[0].double().numpy()
        p = np.exp(logits - logits.max())
        p /= p.sum()
        order = np.argsort(-logits, kind="stable")
        relays = np.stack([to_world(out.normalised[0, k].double().numpy(), feats) for k in order])
        estimate = ao.straight_line_bound(scenario) * float(torch.exp(out.log_ratio[0].double()))
        return ao.Proposals(relays, tuple(f"hypothesis {k} (p {p[k]:.2f})" for k in order),
                            estimate if np.isfinite(estimate) and estimate > 0 else None, p[order])

    def _checked_features(self, scenario: ao.Scenario, prior):
        if not isinstance(scenario, ao.Scenario):
            raise InputError("scenario", type(scenario).__name__, "must be a Scenario")
        if scenario.relays > self.model.config.max_relays:
            raise InputError("scenario.relays", scenario.relays,
                             f"exceeds the model's max_relays={self.model.config.max_relays}")
        return self._features(scenario, None if prior is None else ao.as_chain(scenario, prior))

    def _features(self, scenario: ao.Scenario, prior):
        """TaskFeatures of (scenario, prior or the library's prior), memoised by identity
        (the entry keeps the scenario alive, so its id cannot be reused meanwhile)."""
        with self._memo_lock:
            hit = self._memo.get(id(scenario))
            if hit is not None and hit[0] is scenario and (prior is None or np.array_equal(prior, hit[1])):
                self._memo.move_to_end(id(scenario))
                return hit[2]
        chosen = self.prior(scenario) if prior is None else prior
        feats = features_from_scenario(scenario, chosen, rng=np.random.default_rng(self.cloud_seed),
                                       n_points=self.model.config.n_points)
        with self._memo_lock:
            self._memo[id(scenario)] = (scenario, chosen, feats)
            while len(self._memo) > _MEMO_SIZE:
                self._memo.popitem(last=False)
        return feats

    def propose(self, scenario: ao.Scenario) -> np.ndarray:
        """(N, 3) relay positions, metres (the warm-start protocol)."""
        return self.predict(scenario)
