"""LoRA adapters (Eq. lora), adaptation mode, the fused-kernel guard, and checkpoints."""

import json
import pathlib
import struct

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("safetensors")

from torch import nn  # noqa: E402

import arm2air_opt as ao  # noqa: E402
from arm2air_learn._checkpoint import load_checkpoint, read_checkpoint_info, save_checkpoint  # noqa: E402
from arm2air_learn._features import collate, features_from_scenario  # noqa: E402
from arm2air_learn._lora import (  # noqa: E402
    LoRALinear, count_parameters, inject_lora, lora_modules, mark_adaptation_trainable, merge_lora, unmerge_lora,
)
from arm2air_learn.model import TransferConfig, TransferPlatform, relay_loss  # noqa: E402
from conftest import wall_scenario  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
SMALL = TransferConfig(d_model=32, heads=4, layers=2, ff_dim=64, dropout=0.0, max_relays=10, lora_rank=4,
                       lora_alpha=8.0)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(scope="module")
def batch():
    scenarios = [wall_scenario(), wall_scenario(relays=4, gateway=[5.0, 5.0, 3.0], target=[85.0, 72.0, 5.0])]
    fs = [features_from_scenario(s, ao.straight_chain(s), rng=np.random.default_rng(i)) for i, s in enumerate(scenarios)]
    teacher = [ao.straight_chain(s)[1:-1] + [0.0, 3.0, 1.0] for s in scenarios]
    return collate(fs, teacher)


def _randomise_adapters(model, scale=0.05):
    with torch.no_grad():
        for m in lora_modules(model).values():
            m.lora_B.normal_(0.0, scale)


# --------------------------------------------------------------------------- LoRALinear

def test_lora_linear_closed_form_and_a_fresh_adapter_changes_nothing():
    base = nn.Linear(6, 5)
    u = torch.randn(4, 3, 6)
    before = base(u)
    lora = LoRALinear(base, rank=2, alpha=6.0)
    assert lora.lora_A.shape == (2, 6) and lora.lora_B.shape == (5, 2) and lora.scale == 3.0
    assert torch.equal(lora(u), before)  # B = 0
    assert lora.lora_A.abs().sum() > 0 and not base.weight.requires_grad and not base.bias.requires_grad
    with torch.no_grad():
        lora.lora_B.normal_()
    expect = u @ base.weight.T + base.bias + 3.0 * (u @ lora.lora_A.T @ lora.lora_B.T)
    torch.testing.assert_close(lora(u), expect, rtol=1e-5, atol=1e-5)
    assert not hasattr(lora, "weight")  # direct readers of .weight fail loudly


def test_merge_and_unmerge_keep_the_output_and_restore_the_weight():
    base = nn.Linear(8, 8)
    w0 = base.weight.detach().clone()
    lora = LoRALinear(base, rank=3, alpha=3.0)
    with torch.no_grad():
        lora.lora_B.normal_()
    u = torch.randn(10, 8)
    out = lora(u)
    lora.merge()
    assert lora.merged
    torch.testing.assert_close(lora(u), out, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(base.weight, w0 + lora.lora_B @ lora.lora_A, rtol=1e-6, atol=1e-6)
    lora.merge()  # idempotent
    lora.unmerge()
    torch.testing.assert_close(base.weight, w0, rtol=0, atol=1e-6)
    torch.testing.assert_close(lora(u), out, rtol=1e-5, atol=1e-5)


def test_bad_adapter_arguments_raise_input_errors():
    with pytest.raises(ao.InputError) as err:
        LoRALinear(nn.Linear(4, 4), rank=0, alpha=1.0)
    assert err.value.field == "rank"
    with pytest.raises(ao.InputError):
        LoRALinear(nn.Conv1d(4, 4, 1), rank=2, alpha=1.0)
    model = TransferPlatform(SMALL)
    with pytest.raises(ao.InputError):
        mark_adaptation_trainable(model)
    model.add_lora()
    with pytest.raises(ao.InputError, match="already"):
        model.add_lora()


# ------------------------------------------------------------------ in the transfer model

def test_adapters_wrap_only_the_feed_forward_layers(batch):
    model = TransferPlatform(SMALL, seed=1).eval()
    with torch.no_grad():
        before = model(batch)
    names = model.add_lora()
    assert names == [f"encoder.layers.{i}.{n}" for i in range(SMALL.layers) for n in ("linear1", "linear2")]
    with torch.no_grad():
        assert torch.equal(model(batch), before)  # a new adapter changes nothing


def test_outputs_equal_before_and_after_merge_in_eval_mode(batch):
    model = TransferPlatform(SMALL, seed=2)
    model.add_lora()
    _randomise_adapters(model)
    model.eval()
    with torch.no_grad():
        unmerged = model(batch)
        merge_lora(model)
        merged = model(batch)
        unmerge_lora(model)
        again = model(batch)
    torch.testing.assert_close(merged, unmerged, rtol=0, atol=1e-4)
    torch.testing.assert_close(again, unmerged, rtol=0, atol=1e-4)
    # and the adapters do act: switching them off moves the output
    with torch.no_grad():
        for m in lora_modules(model).values():
            m.lora_B.zero_()
        assert (model(batch) - unmerged).abs().max() > 1e-3


def test_the_fused_encoder_kernel_is_never_used(batch, monkeypatch):
    calls = []
    fused = torch._transformer_encoder_layer_fwd

    def spy(*args, **kwargs):
        calls.append(1)
        return fused(*args, **kwargs)

    monkeypatch.setattr(torch, "_transformer_encoder_layer_fwd", spy)
    # the spy sees the fused kernel when it runs: a plain layer in eval without autograd
    plain = nn.TransformerEncoderLayer(16, 2, 32, batch_first=True, norm_first=True).eval()
    with torch.no_grad():
        plain(torch.randn(2, 5, 16))
    assert calls, "the fused kernel should run for a plain layer (the spy is blind otherwise)"
    calls.clear()
    # a LoRA-wrapped generic encoder and the transfer platform: Python path, adapters applied
    enc = nn.TransformerEncoder(nn.TransformerEncoderLayer(16, 2, 32, batch_first=True, norm_first=True), 2,
                                enable_nested_tensor=False)
    inject_lora(enc, rank=2, alpha=2.0)
    _randomise_adapters(enc, 0.3)
    enc.eval()
    x = torch.randn(2, 5, 16)
    with torch.inference_mode():
        out = enc(x)
        merge_lora(enc)
        torch.testing.assert_close(enc(x), out, rtol=0, atol=1e-4)
    model = TransferPlatform(SMALL, seed=3)
    model.add_lora()
    model.eval()
    with torch.no_grad():
        model(batch)
    assert not calls


def test_one_adaptation_step_moves_only_adapters_queries_and_head(batch):
    model = TransferPlatform(SMALL, seed=4)
    model.add_lora()
    trainable, total = model.adaptation_mode()
    named = dict(model.named_parameters())
    expect = {n for n in named if "lora_" in n or n == "query_embed" or n.startswith(("head.", "score_head."))}
    assert {n for n, p in named.items() if p.requires_grad} == expect
    assert trainable == sum(named[n].numel() for n in expect) and (trainable, total) == count_parameters(model)
    before = {n: p.detach().clone() for n, p in named.items()}
    model.train()
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    loss = relay_loss(model(batch), batch.target, batch.relay_valid)
    loss.backward()
    opt.step()
    moved = {n for n, p in named.items() if not torch.equal(p.detach(), before[n])}
    assert moved <= expect
    assert any(n.endswith("lora_B") for n in moved) and "query_embed" in moved
    assert any(n.startswith("head.") for n in moved)


# -------------------------------------------------------------------------- checkpoints

@pytest.mark.parametrize("stage", ["source", "adapted", "merged"])
def test_checkpoint_round_trip_gives_identical_outputs(tmp_path, batch, stage):
    model = TransferPlatform(SMALL, seed=5)
    if stage != "source":
        model.add_lora()
        _randomise_adapters(model)
    if stage == "merged":
        merge_lora(model)
    model.eval()
    with torch.no_grad():
        out = model(batch)
    folder = save_checkpoint(tmp_path / "ckpt", model, SMALL, {"stage": stage, "epochs": 3, "rmse_m": 3.1})
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "model.safetensors"]
    info = read_checkpoint_info(folder)
    assert info["stage"] == stage and info["meta"]["epochs"] == 3 and info["config"]["d_model"] == 32
    assert (info["lora"] is None) == (stage == "source")
    if info["lora"] is not None:
        assert info["lora"]["merged"] == (stage == "merged") and info["lora"]["rank"] == 4
    loaded = load_checkpoint(folder)
    assert not loaded.training and loaded.config == SMALL
    with torch.no_grad():
        assert torch.equal(loaded(batch), out)
    if stage == "merged":  # the merge state survives: unmerging restores the saved W0 - delta
        unmerge_lora(loaded)
        unmerge_lora(model)
        assert all(torch.equal(v, model.state_dict()[k]) for k, v in loaded.state_dict().items())


def test_checkpoint_files_hold_no_pickle(tmp_path):
    model = TransferPlatform(SMALL, seed=6)
    folder = save_checkpoint(tmp_path, model, meta={"stage": "source"})
    raw = (folder / "model.safetensors").read_bytes()
    header_len = struct.unpack("<Q", raw[:8])[0]
    header = json.loads(raw[8 : 8 + header_len])  # safetensors: a JSON header, then raw tensor bytes
    assert set(header) - {"__metadata__"} == set(model.state_dict())
    assert b"\x80\x04" not in raw[:2] and json.loads((folder / "config.json").read_text())["format"]
    for path in (ROOT / "arm2air_learn").rglob("*.py"):
        text = path.read_text()
        assert "torch.load" not in text and "import pickle" not in text, path


def test_checkpoint_errors_name_the_problem(tmp_path):
    model = TransferPlatform(SMALL, seed=7)
    with pytest.raises(ao.InputError) as err:
        save_checkpoint(tmp_path / "a", model, TransferConfig())
    assert err.value.field == "config"
    with pytest.raises(ao.InputError) as err:
        save_checkpoint(tmp_path / "b", model, meta={"when": object()})
    assert err.value.field == "meta"
    with pytest.raises(ao.InputError):
        load_checkpoint(tmp_path / "missing")
    folder = save_checkpoint(tmp_path / "c", model)
    info = json.loads((folder / "config.json").read_text())
    info["config"]["d_model"] = 64
    (folder / "config.json").write_text(json.dumps(info))
    with pytest.raises(ao.InputError) as err:
        load_checkpoint(folder)
    assert err.value.field == "model.safetensors"
