"""K hypotheses per task: the mirror augmentation is an exact symmetry, winner-takes-all
trains the nearest hypothesis, the score head ranks them, and the provider hands them to
the refinement best first with its estimate of the optimum."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import arm2air_opt as ao  # noqa: E402
from arm2air_learn._checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from arm2air_learn._features import collate, features_from_scenario, mirrored, to_output, to_world  # noqa: E402
from arm2air_learn._provider import TransformerWarmStart  # noqa: E402
from arm2air_learn.model import Hypotheses, TransferConfig, TransferPlatform, hypotheses_loss  # noqa: E402
from conftest import wall_scenario  # noqa: E402

TINY = TransferConfig(d_model=16, heads=2, layers=1, ff_dim=32, dropout=0.0, max_relays=8, lora_rank=2,
                      lora_alpha=4.0, hypotheses=3)


def _features(scn, seed=0):
    return features_from_scenario(scn, ao.straight_chain(scn), rng=np.random.default_rng(seed))


def test_the_mirror_image_keeps_the_world_and_flips_the_task_frame():
    scn = wall_scenario(gateway=[5.0, 20.0, 3.0], target=[85.0, 70.0, 5.0])   # an oblique axis
    f = _features(scn)
    m = mirrored(f)
    x = np.random.default_rng(1).uniform(f.lo, f.hi, (6, 3))
    # the same world point has the mirrored output coordinates, and maps back to itself
    np.testing.assert_allclose(to_output(x, m), to_output(x, f) * [1, -1, 1], atol=1e-12)
    np.testing.assert_allclose(to_world(to_output(x, m), m), x, atol=1e-9)
    # the obstacles are the same world points, seen from the other side
    np.testing.assert_allclose(m.cloud[:, 1], -f.cloud[:, 1])
    np.testing.assert_allclose(m.origin + m.scale * m.cloud @ m.rotation, f.origin + f.scale * f.cloud @ f.rotation,
                               atol=1e-9)
    twice = mirrored(m)
    for name in ("scene", "cloud", "skeleton", "rotation", "out_center"):
        np.testing.assert_array_equal(getattr(twice, name), getattr(f, name))


def test_winner_takes_all_trains_the_nearest_hypothesis_most():
    target = torch.zeros(1, 2, 3)
    valid = torch.ones(1, 2, dtype=torch.bool)
    chains = torch.tensor([[[[1.0, 0, 0]] * 2, [[0.1, 0, 0]] * 2, [[3.0, 0, 0]] * 2]], requires_grad=True)
    logits = torch.zeros(1, 3, requires_grad=True)
    out = Hypotheses(chains, logits, torch.zeros(1))
    loss, parts = hypotheses_loss(out, target, valid, torch.tensor([float("nan")]), spread=0.05)
    assert parts["relay"] == pytest.approx(0.01)          # the nearest one's mean squared distance
    loss.backward()
    g = chains.grad.abs().sum(dim=(2, 3))[0]
    assert g[1] > 5 * g[0] and g[1] > g[2] / 3           # the winner gets the full gradient
    assert logits.grad[0, 1] < 0 < logits.grad[0, 0]     # and the score is pushed towards it


def test_the_ratio_head_learns_only_where_the_ratio_is_known():
    chains = torch.zeros(2, 1, 1, 3)
    head = torch.zeros(2, requires_grad=True)
    out = Hypotheses(chains, torch.zeros(2, 1), head)
    loss, parts = hypotheses_loss(out, torch.zeros(2, 1, 3), torch.ones(2, 1, dtype=torch.bool),
                                  torch.tensor([0.1, float("nan")]), ratio_weight=1.0)
    loss.backward()
    assert parts["ratio"] == pytest.approx(0.01)
    assert head.grad[0] != 0 and head.grad[1] == 0


def test_the_top_hypothesis_is_the_best_ranked_and_the_provider_ranks_them(tmp_path):
    model = TransferPlatform(TINY, seed=3)
    with torch.no_grad():
        model.head[-1].weight.normal_(0, 0.5)            # hypotheses that differ visibly
        model.score_head[-1].bias.copy_(torch.tensor([0.0, 2.0, -1.0, 0.05]))
    scn = wall_scenario()
    batch = collate([_features(scn)])
    out = model.hypotheses(batch)
    assert out.normalised.shape == (1, 3, scn.relays, 3) and out.logits.shape == (1, 3)
    top = int(out.logits.argmax())
    torch.testing.assert_close(model.normalised(batch)[0], out.normalised[0, top])
    save_checkpoint(tmp_path / "ck", model, meta={"stage": "scratch"})
    provider = TransformerWarmStart.from_checkpoint(tmp_path / "ck")
    got = provider.proposals(scn, prior=ao.straight_chain(scn))     # the inputs of `batch`
    assert got.relays.shape == (3, scn.relays, 3) and len(got.labels) == 3
    assert got.labels[0].startswith(f"hypothesis {top} ")
    np.testing.assert_allclose(got.relays[0], provider.predict(scn, ao.straight_chain(scn)))
    straight = np.linalg.norm(scn.target - scn.gateway) / scn.n_hops
    assert got.longest_hop_estimate_m == pytest.approx(straight * np.exp(float(out.log_ratio[0].detach())), rel=1e-5)
    got = provider.proposals(scn)                                       # the library's prior
    res = ao.solve(scn, warm_start=provider, time_limit=60)
    assert res.feasible and res.solver.gate.learned_estimate_m == pytest.approx(got.longest_hop_estimate_m)


def test_a_checkpoint_from_before_the_hypotheses_is_refused_with_the_reason(tmp_path):
    save_checkpoint(tmp_path / "ck", TransferPlatform(TINY, seed=0), meta={"stage": "scratch"})
    info = json.loads((tmp_path / "ck" / "config.json").read_text())
    info["format_version"] = 1
    (tmp_path / "ck" / "config.json").write_text(json.dumps(info))
    with pytest.raises(ao.InputError, match="predates the hypotheses"):
        load_checkpoint(tmp_path / "ck")
