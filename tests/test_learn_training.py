"""Training stages and teachers: loss goes down, seeds reproduce, adaptation moves only
its own weights, and teachers round-trip through the cache."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import arm2air_opt as ao  # noqa: E402
from arm2air_learn._align import AlignedPriorStart, normalise_skeleton  # noqa: E402
from arm2air_learn._features import collate, features_from_scenario  # noqa: E402
from arm2air_learn._teachers import (  # noqa: E402
    Teacher, TeacherSettings, build_teachers, swap_endpoints, swapped_teacher, teacher_key,
)
from arm2air_learn._training import (  # noqa: E402
    Sample, TrainSettings, pose_on_chord, prepare_model, run_stage, task_rmse, teacher_samples, train_model,
    validate,
)
from arm2air_learn.model import TransferConfig, hypotheses_loss  # noqa: E402
from conftest import detour_chain, wall_scenario  # noqa: E402

TINY = TransferConfig(d_model=16, heads=2, layers=1, ff_dim=32, dropout=0.0, max_relays=8, lora_rank=2,
                      lora_alpha=4.0)


def _library(seed=0, m=8):
    rng = np.random.default_rng(seed)
    arms = [np.vstack([np.zeros(3), np.cumsum(rng.normal(size=(6, 3)) * 0.3 + [0.4, 0, 0.05], axis=0)])
            for _ in range(m)]
    return AlignedPriorStart(arms)


def _samples(n=6, swap=True, mirror=False):
    scn = wall_scenario()
    teacher = Teacher(scn, detour_chain(scn)[1:-1], "geometric")
    lib = _library()
    return teacher_samples([teacher] * (n // 2 if swap else n), lib, rng=np.random.default_rng(0), swap=swap,
                           mirror=mirror)


def test_tiny_training_lowers_the_loss():
    # Without the swapped twins or mirror images: the wall map is mirror-symmetric, so a
    # teacher and its twin have the same inputs in the task frame and mirrored targets, which
    # one chain can only fit by the straight line (the next test gives them two hypotheses).
    samples = _samples(4, swap=False)
    s = TrainSettings(epochs=30, batch_size=4, lr=3e-3, warmup_steps=2, seed=0, threads=1)
    model = prepare_model("scratch", config=TINY, seed=0)
    before = float(np.mean(task_rmse(model, samples)))
    log = train_model(model, samples, s, progress=False)
    after = float(np.mean(task_rmse(model, samples)))
    assert after < 0.7 * before
    assert log[-1]["train_loss"] < log[0]["train_loss"]
    assert len(log) == 30 and log[-1]["step"] == 30


def test_two_hypotheses_take_the_two_sides_of_a_symmetric_wall():
    # The mirror image of the wall map has the same inputs and the mirrored detour: one chain
    # can only average them (the straight line), the best of two hypotheses fits both.
    samples = _samples(4, swap=False, mirror=True)
    assert {s.label.endswith("mirrored") for s in samples} == {True, False}
    s = TrainSettings(epochs=40, batch_size=8, lr=3e-3, warmup_steps=2, seed=0, threads=1)
    model = prepare_model("scratch", config=TransferConfig(**{**TINY.to_dict(), "hypotheses": 2}), seed=0)
    before = float(np.mean(task_rmse(model, samples, best_of_k=True)))
    train_model(model, samples, s, progress=False)
    best = float(np.mean(task_rmse(model, samples, best_of_k=True)))
    top1 = float(np.mean(task_rmse(model, samples)))
    assert best < 0.5 * before
    assert top1 > 2 * best             # the inputs are equal: no score can tell the sides apart


def test_one_validation_pass_gives_the_top1_rmse_and_the_training_loss():
    samples = _samples(4, swap=False, mirror=True)
    model = prepare_model("scratch", config=TransferConfig(**{**TINY.to_dict(), "hypotheses": 2}), seed=1)
    rmse, loss = validate(model, samples, batch_size=3)          # batches that split the set
    assert rmse == pytest.approx(float(np.mean(task_rmse(model, samples))), rel=1e-6)
    batch = collate([s.features for s in samples], [s.target for s in samples])
    ratio = torch.tensor([s.log_ratio for s in samples], dtype=torch.float32)
    with torch.no_grad():
        whole, _ = hypotheses_loss(model.eval().world_hypotheses(batch), batch.target, batch.relay_valid, ratio)
    assert loss == pytest.approx(float(whole), rel=1e-5)


def test_same_seed_same_weights_other_seed_other_weights():
    samples = _samples(4)

    def run(seed):
        s = TrainSettings(epochs=3, batch_size=2, seed=seed, threads=1)
        return run_stage("scratch", samples, s, config=TINY, progress=False).model.state_dict()

    a, b, c = run(3), run(3), run(4)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a)


def test_adapt_moves_only_adapters_queries_and_head(tmp_path):
    samples = _samples(4)
    pre = run_stage("pretrain", samples, TrainSettings(epochs=1, batch_size=4, threads=1), config=TINY,
                    out_dir=tmp_path / "pre", progress=False)
    assert (tmp_path / "pre" / "model.safetensors").is_file() and (tmp_path / "pre" / "loss.csv").is_file()
    base = {k: v.clone() for k, v in pre.model.state_dict().items()}
    res = run_stage("adapt", samples, TrainSettings(epochs=2, batch_size=2, lr=1e-2, threads=1),
                    init=tmp_path / "pre", out_dir=tmp_path / "adapt", progress=False)
    after = {k.replace(".base.", "."): v for k, v in res.model.state_dict().items()}  # wrapped W0 -> its old name
    moved = {k for k in after if k in base and not torch.equal(after[k], base[k])}
    new = {k for k in after if k not in base}
    assert len(new) + len(base) == len(after)
    assert moved and all(k.startswith(("query_embed", "head", "score_head")) for k in moved), moved
    assert new and all(k.endswith(("lora_A", "lora_B")) for k in new)
    assert any(k.endswith("lora_B") and after[k].abs().sum() > 0 for k in new)   # B left zero
    assert res.trainable < res.total
    info = json.loads((tmp_path / "adapt" / "config.json").read_text())
    assert info["stage"] == "adapt" and info["lora"]["merged"] is False


def test_pose_on_chord_inverts_normalisation():
    rng = np.random.default_rng(1)
    skel = np.vstack([[0.1, -0.2, 0.3], [0.1, -0.2, 0.3] + np.cumsum(rng.normal(size=(7, 3)), axis=0)])
    p_hat = normalise_skeleton(skel, len(skel))
    back = pose_on_chord(p_hat, skel[0], skel[-1])
    from arm2air_learn._align import resample_polyline
    np.testing.assert_allclose(back, resample_polyline(skel, len(skel)), atol=1e-9)


def test_teacher_cache_round_trip(tmp_path, monkeypatch):
    scn = ao.generate_city("uniform", 3)
    calls = []
    import arm2air_learn._teachers as T

    real = T.solve_teacher

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(T, "_solve_job", lambda job: counted(ao.scenario_from_dict(job[0]), job[1],
                                                              TeacherSettings(**job[2])))
    settings = TeacherSettings(time_limit_s=20.0)
    first = build_teachers([scn], "geometric", settings=settings, cache_dir=tmp_path, workers=1, progress=False)
    second = build_teachers([scn], "geometric", settings=settings, cache_dir=tmp_path, workers=1, progress=False)
    assert len(calls) == 1 and len(first) == len(second) == 1
    np.testing.assert_array_equal(first[0].relays, second[0].relays)
    assert ao.evaluate(scn, first[0].chain).feasible
    key = teacher_key(scn, "geometric", settings)
    side = json.loads((tmp_path / "teachers" / f"geometric_{key}.json").read_text())
    assert side["has_teacher"] and side["spec"]["seed"] == 3
    with np.load(tmp_path / "teachers" / f"geometric_{key}.npz", allow_pickle=False) as data:
        np.testing.assert_array_equal(data["relays"], first[0].relays)
    assert teacher_key(scn, "communication", settings) != key
    assert teacher_key(scn, "geometric", TeacherSettings(time_limit_s=21.0)) != key


def test_swapped_teacher_is_the_reversed_chain():
    scn = wall_scenario()
    t = Teacher(scn, detour_chain(scn)[1:-1], "geometric")
    twin = swapped_teacher(t)
    assert twin is not None
    np.testing.assert_array_equal(twin.scenario.gateway, scn.target)
    np.testing.assert_array_equal(twin.relays, t.relays[::-1])
    assert ao.evaluate(swap_endpoints(scn), twin.chain).feasible


def test_bad_settings_name_the_field():
    with pytest.raises(ao.InputError, match="batch_size"):
        TrainSettings(batch_size=0)
    with pytest.raises(ao.InputError, match="init"):
        prepare_model("adapt", config=TINY)
    with pytest.raises(ao.InputError, match="kind"):
        Teacher(wall_scenario(), np.zeros((7, 3)), "other")


def test_sample_features_match_the_task():
    s = _samples(2)[0]
    assert isinstance(s, Sample) and s.target.shape == (7, 3)
    f = features_from_scenario(wall_scenario(), _library().query(wall_scenario())[1], rng=np.random.default_rng(0))
    assert f.skeleton.shape == s.features.skeleton.shape
