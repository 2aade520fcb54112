"""Task features, the transfer platform and its parameter budget."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import arm2air_opt as ao  # noqa: E402
from arm2air_learn._align import align_skeleton, normalise_skeleton  # noqa: E402
from arm2air_learn._features import (  # noqa: E402
    EXTRA_FIELDS, GLOBAL_DIM, SCENE_FIELDS, TaskInput, box_point_cloud, collate, features_from_scenario, scene_features,
    task_from_boxes, task_from_scenario, to_output, to_world,
)
from arm2air_learn._lora import count_parameters  # noqa: E402
from arm2air_learn.model import (TransferConfig, TransferPlatform, hypotheses_loss, output_to_world,  # noqa: E402
                                 relay_loss)
from conftest import wall_scenario  # noqa: E402

SMALL = TransferConfig(d_model=32, heads=4, layers=2, ff_dim=64, dropout=0.0, max_relays=10, lora_rank=4,
                       lora_alpha=8.0)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def _prior(scn, seed=0):
    rng = np.random.default_rng(seed)
    arm = np.vstack([np.zeros(3), np.cumsum(rng.normal(size=(8, 3)) * 0.3 + [0.4, 0, 0.05], axis=0)])
    return align_skeleton(normalise_skeleton(arm, scn.relays + 2), scn)


def _features(scn, seed=0):
    return features_from_scenario(scn, _prior(scn, seed), rng=np.random.default_rng(seed))


def _diagonal_scenario():
    """Gateway-target axis at about 40 degrees to the world axes: the output box is rotated."""
    return wall_scenario(gateway=[5.0, 5.0, 3.0], target=[85.0, 72.0, 5.0])


# ------------------------------------------------------------------------------- features

def test_features_live_in_the_task_frame():
    scn = wall_scenario()
    f = _features(scn)
    half_diag = 0.5 * np.linalg.norm(scn.workspace.size)
    assert f.scale == pytest.approx(half_diag)
    assert f.scene.shape == (GLOBAL_DIM,) == (len(SCENE_FIELDS),) and f.cloud.shape == (96, 3) and f.cloud_valid.all()
    # g = (5, 45, 3), t = (85, 45, 5): midpoint (45, 45, 4); x along g->t
    np.testing.assert_allclose(f.skeleton[0], [-40 / half_diag, 0, -1 / half_diag], atol=1e-12)
    np.testing.assert_allclose(f.skeleton[-1], [40 / half_diag, 0, 1 / half_diag], atol=1e-12)
    np.testing.assert_allclose(f.scene[:6], np.concatenate([f.skeleton[0], f.skeleton[-1]]), atol=1e-12)
    assert f.scene[16] == pytest.approx(13.5 / half_diag) and f.scene[19] == pytest.approx(300 / 8100)
    # the frame is a rotation: world distances / L are kept
    pair = lambda x: np.linalg.norm(x[:, None] - x[None], axis=2)  # noqa: E731
    prior = _prior(scn)
    np.testing.assert_allclose(pair(f.skeleton), pair(prior) / half_diag, atol=1e-12)


@pytest.mark.parametrize("make", [wall_scenario, _diagonal_scenario])
def test_output_map_lands_in_the_feasible_box_and_inverts_inside_it(make):
    scn = make()
    f = _features(scn)
    ws = scn.workspace
    a = np.random.default_rng(1).uniform(-1, 1, size=(500, 3))
    a[:8] = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T  # the corners
    x = to_world(a, f)
    assert np.all(x >= ws.min) and np.all(x <= ws.max)
    assert np.all(x[:, 2] >= ws.z_min) and np.all(x[:, 2] <= ws.z_max)
    prior = _prior(scn)[1:-1]
    np.testing.assert_allclose(to_world(to_output(prior, f), f), prior, atol=1e-9)


def test_arm_scene_uses_the_same_features():
    rng = np.random.default_rng(2)
    boxes_min = np.array([[0.3, -0.2, 0.0], [0.1, 0.3, 0.0]])
    boxes_max = np.array([[0.5, 0.2, 0.6], [0.3, 0.5, 0.3]])
    cloud = box_point_cloud(boxes_min, boxes_max, 96, rng=rng)
    on_face = np.zeros(len(cloud), dtype=bool)
    for lo, hi in zip(boxes_min, boxes_max):
        inside = np.all((cloud >= lo - 1e-12) & (cloud <= hi + 1e-12), axis=1)
        face = np.any(np.isclose(cloud, lo) | np.isclose(cloud, hi), axis=1)
        on_face |= inside & face
    assert on_face.all() and not np.any(np.isclose(cloud[:, 2], 0.0))  # never the floor
    prior = np.linspace([0.0, 0.0, 0.1], [0.6, 0.1, 0.4], 9)
    task = task_from_boxes([0, 0, 0.1], [0.6, 0.1, 0.4], [-0.8, -0.8, 0.0], [0.8, 0.8, 1.2], 0.0, 1.2,
                           boxes_min, boxes_max, prior, rng=rng)
    f = scene_features(task)
    assert task.n_relays == 7 and f.scene.shape == (GLOBAL_DIM,) and task.extras[2] == 2
    up = TaskInput([0, 0, 0.1], [0, 0, 0.9], [-1, -1, 0], [1, 1, 1], 0, 1, np.zeros((0, 3)),
                   np.linspace([0, 0, 0.1], [0, 0, 0.9], 5), 3, {"r_max": 0.3})
    g = scene_features(up)  # base -> flange straight up: world x is the task x
    assert np.all(np.isfinite(g.scene)) and not g.cloud_valid.any()
    np.testing.assert_allclose(g.rotation, np.eye(3))
    with pytest.raises(ao.InputError) as err:
        TaskInput([0, 0, 0], [1, 0, 0], [-1, -1, 0], [1, 1, 1], 0, 1, np.zeros((0, 3)),
                  np.zeros((5, 3)), 3, {"speed": 1.0})
    assert err.value.field == "extras.speed" and len(EXTRA_FIELDS) == 6


def test_task_from_scenario_reads_the_scenario():
    scn = ao.generate_city("grid", 3)
    task = task_from_scenario(scn, _prior(scn), rng=np.random.default_rng(0))
    assert task.n_relays == scn.relays and np.array_equal(task.prior[0], scn.gateway)
    assert task.extras[0] == scn.r_max and task.extras[2] == len(scn.buildings)
    assert task.extras[5] == pytest.approx(max(b.height for b in scn.buildings))


def test_collate_pads_tasks_of_different_relay_counts():
    small, big = wall_scenario(relays=3), ao.generate_city("grid", 3, relays=7)
    fs = [_features(small), _features(big)]
    batch = collate(fs, targets=[_prior(small)[1:-1], _prior(big)[1:-1]])
    assert batch.skeleton.shape == (2, 9, 3) and batch.relay_valid.sum(1).tolist() == [3, 7]
    assert batch.skeleton_valid.sum(1).tolist() == [5, 9] and batch.target.shape == (2, 7, 3)
    assert batch.scene.dtype == torch.float32 and batch.n_relays.tolist() == [3, 7]
    assert torch.all(batch.target[0, 3:] == 0)
    with pytest.raises(ao.InputError):
        collate(fs, targets=[_prior(small)[1:-1]])


# ---------------------------------------------------------------------------------- model

def _batch(seeds=(0, 1), scenarios=None):
    scenarios = scenarios or [wall_scenario(), _diagonal_scenario()]
    return collate([_features(s, seed) for s, seed in zip(scenarios, seeds)])


def test_predictions_lie_in_the_workspace_and_corridor_for_random_inputs():
    model = TransferPlatform(SMALL, seed=1).eval()
    with torch.no_grad():
        for p in model.head[-1].parameters():
            p.mul_(50.0)  # saturate the tanh: outputs pushed onto the box faces
    scenarios = [wall_scenario(), _diagonal_scenario(), ao.generate_city("downtown", 5, relays=9)]
    batch = _batch((0, 1, 2), scenarios)
    x = model(batch).detach().double().numpy()
    for i, scn in enumerate(scenarios):
        relays = x[i, : scn.relays]
        ws = scn.workspace
        tol = 1e-5  # float32 rounding of the world map
        assert np.all(relays >= ws.min - tol) and np.all(relays <= ws.max + tol)
        assert np.all(relays[:, 2] >= ws.z_min - tol) and np.all(relays[:, 2] <= ws.z_max + tol)
    exact = model.predict([_features(s, i) for i, s in enumerate(scenarios)])
    for scn, relays in zip(scenarios, exact):  # float64 path: inside with no tolerance
        assert relays.dtype == np.float64 and relays.shape == (scn.relays, 3)
        assert ao.evaluate_many(scn, ao.as_chain(scn, relays)[None]).relay_altitude_ok.all()
        assert ao.evaluate(scn, relays).relay_in_workspace.all()


def test_torch_and_numpy_output_maps_agree():
    fs = [_features(wall_scenario()), _features(_diagonal_scenario(), 1)]
    batch = collate(fs)
    a = torch.rand(2, 7, 3, dtype=torch.float32) * 2 - 1
    world = output_to_world(a, batch).double().numpy()
    for i, f in enumerate(fs):
        np.testing.assert_allclose(world[i], to_world(a[i].double().numpy(), f), atol=2e-4)


def test_masks_change_the_output_and_drop_the_masked_tokens_entirely():
    model = TransferPlatform(SMALL, seed=2).eval()
    batch = _batch()
    with torch.no_grad():
        full = model(batch)
        no_pts = model(batch, mask_points=True)
        no_skel = model(batch, mask_skeleton=True)
        assert (full - no_pts).abs().max() > 1e-3 and (full - no_skel).abs().max() > 1e-3
        # masked tokens cannot leak: garbage in the masked group leaves the output unchanged
        junk = collate([_features(wall_scenario(), 5), _features(_diagonal_scenario(), 6)])
        swapped = type(batch)(**{**batch.__dict__, "cloud": junk.cloud * 7.0, "skeleton": junk.skeleton * 3.0})
        both = model(batch, mask_points=True, mask_skeleton=True)
        torch.testing.assert_close(model(swapped, mask_points=True, mask_skeleton=True), both, rtol=0, atol=1e-5)
        # a per-task mask equals masking that task alone
        per_task = model(batch, mask_points=torch.tensor([True, False]))
        torch.testing.assert_close(per_task[0], no_pts[0], rtol=0, atol=1e-5)
        torch.testing.assert_close(per_task[1], full[1], rtol=0, atol=1e-5)


def test_batched_prediction_equals_one_task_at_a_time():
    model = TransferPlatform(SMALL, seed=3).eval()
    scenarios = [wall_scenario(relays=3), ao.generate_city("grid", 3, relays=8)]
    fs = [_features(s, i) for i, s in enumerate(scenarios)]
    with torch.no_grad():
        together = model(collate(fs))
        for i, f in enumerate(fs):
            alone = model(collate([f]))
            torch.testing.assert_close(together[i, : f.n_relays], alone[0], rtol=0, atol=1e-4)


def test_gradients_reach_every_parameter_and_the_loss_is_eq_loss():
    model = TransferPlatform(SMALL, seed=4).train()
    scenarios = [wall_scenario(), _diagonal_scenario()]
    fs = [_features(s, i) for i, s in enumerate(scenarios)]
    teacher = [ao.straight_chain(s)[1:-1] for s in scenarios]
    batch = collate(fs, teacher)
    pred = model(batch)
    loss = relay_loss(pred, batch.target, batch.relay_valid)
    by_hand = np.mean([np.mean(np.sum((pred[i].detach().numpy() - teacher[i]) ** 2, axis=1)) for i in range(2)])
    assert loss.item() == pytest.approx(by_hand, rel=1e-5)
    # the training loss: winner-takes-all over the hypotheses, the score and the ratio heads
    total, _ = hypotheses_loss(model.world_hypotheses(batch), batch.target, batch.relay_valid,
                               torch.tensor([0.05, 0.0]))
    total.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
    assert model.query_embed.grad[SMALL.max_relays - 1].abs().sum() == 0  # unused query slot


def test_default_config_matches_the_paper_parameter_budget():
    model = TransferPlatform(seed=0)
    c = model.config
    d, f, n_layers, r, nq, g = c.d_model, c.ff_dim, c.layers, c.lora_rank, c.max_relays, c.scene_dim
    layer = 4 * d * d + 4 * d + 2 * d * f + f + d + 4 * d  # attention, feed-forward, two norms
    mlp = lambda n_in: n_in * d + d + d * d + d  # noqa: E731
    k = c.hypotheses
    head = d * d + d + 3 * k * d + 3 * k                    # K chains
    score = 2 * d * (d // 2) + d // 2 + (k + 1) * (d // 2) + (k + 1)   # K logits and the ratio estimate
    total = n_layers * layer + 2 * d + mlp(g) + 2 * mlp(3) + nq * d + 4 * d + (nq + 2) * d + head + score
    trainable, counted = count_parameters(model)
    assert counted == trainable == total == 1_403_889
    assert abs(total / 1.383e6 - 1) < 0.02  # the paper's 1.383 M; the score head adds 1 %
    model.add_lora()
    adapt, with_lora = model.adaptation_mode()
    assert with_lora - total == n_layers * 2 * r * (d + f)
    assert adapt == n_layers * 2 * r * (d + f) + nq * d + head + score == 148_497
    # the paper's 0.134 M, for its single chain without a score head
    assert abs((adapt - score - 3 * (k - 1) * (d + 1)) / 0.134e6 - 1) < 0.01


def test_same_seed_same_weights_and_the_global_rng_is_left_alone():
    before = torch.random.get_rng_state()
    a, b = TransferPlatform(SMALL, seed=7), TransferPlatform(SMALL, seed=7)
    assert torch.equal(torch.random.get_rng_state(), before)
    c = TransferPlatform(SMALL, seed=8)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    torch.manual_seed(3)
    d = TransferPlatform(SMALL)
    torch.manual_seed(3)
    e = TransferPlatform(SMALL)
    assert all(torch.equal(v, e.state_dict()[k]) for k, v in d.state_dict().items())


def test_config_is_validated_and_too_many_relays_are_refused():
    with pytest.raises(ao.InputError) as err:
        TransferConfig(d_model=30, heads=4)
    assert err.value.field == "heads"
    with pytest.raises(ao.InputError):
        TransferConfig(dropout=1.5)
    with pytest.raises(ao.InputError) as err:
        TransferConfig.from_dict({"d_model": 32, "colour": "red"})
    assert err.value.field == "config.colour"
    model = TransferPlatform(TransferConfig(d_model=16, heads=2, layers=1, ff_dim=16, max_relays=4))
    with pytest.raises(ao.InputError, match="max_relays"):
        model(_batch())
