"""The learned warm start: checkpoints load into it, proposals are (N, 3), inside the
workspace and the corridor, deterministic, and fit the warm-start protocol."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import arm2air_opt as ao  # noqa: E402
from arm2air_opt.refine._warmstart import WarmStart  # noqa: E402
from arm2air_learn._checkpoint import read_checkpoint_info, save_checkpoint  # noqa: E402
from arm2air_learn._provider import DEFAULT_CHECKPOINT, SOURCE_LIBRARY, TransformerWarmStart  # noqa: E402
from arm2air_learn._training import save_compact_checkpoint  # noqa: E402
from arm2air_learn.model import TransferConfig, TransferPlatform  # noqa: E402
from conftest import wall_scenario  # noqa: E402

TINY = TransferConfig(d_model=16, heads=2, layers=1, ff_dim=32, dropout=0.0, max_relays=8, lora_rank=2,
                      lora_alpha=4.0)


def _inside(scn, relays):
    ws = scn.workspace
    tol = 1e-9
    return (np.all(relays >= ws.min - tol) and np.all(relays <= ws.max + tol)
            and np.all(relays[:, 2] >= ws.z_min - tol) and np.all(relays[:, 2] <= ws.z_max + tol))


def test_tiny_checkpoint_loads_and_proposes_inside(tmp_path):
    model = TransferPlatform(TINY, seed=0)
    model.add_lora()
    save_checkpoint(tmp_path / "ck", model, meta={"stage": "adapt"})
    ws = TransformerWarmStart.from_checkpoint(tmp_path / "ck")
    assert isinstance(ws, WarmStart)
    again = TransformerWarmStart.from_checkpoint(tmp_path / "ck")     # a second provider: nothing cached
    assert again is not ws
    for make in (wall_scenario, lambda: wall_scenario(gateway=[5.0, 5.0, 3.0], target=[85.0, 72.0, 5.0])):
        scn = make()
        relays = ws.propose(scn)
        assert relays.shape == (scn.relays, 3) and np.all(np.isfinite(relays))
        assert _inside(scn, relays)
        # Deterministic (fixed point-cloud seed): a fresh provider on an equal, newly built
        # scenario, so no features memoised for the first object are reused.
        fresh = make()
        assert fresh is not scn and fresh == scn
        np.testing.assert_array_equal(relays, again.propose(fresh))
    # and the prediction depends on the map: the second map gives other relays
    assert not np.allclose(ws.propose(wall_scenario()),
                           ws.propose(wall_scenario(gateway=[5.0, 5.0, 3.0], target=[85.0, 72.0, 5.0])))
    # it plugs into the protocol checker of arm2air_opt
    from arm2air_opt.refine._warmstart import propose_relays
    assert propose_relays(ws, wall_scenario()).shape == (7, 3)


def test_compact_checkpoint_matches_the_float32_model(tmp_path):
    model = TransferPlatform(TINY, seed=1)
    model.add_lora()
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("lora_B"):
                p.normal_(0, 0.05)
    save_checkpoint(tmp_path / "f32", model)
    save_compact_checkpoint(model, tmp_path / "f16")
    info = read_checkpoint_info(tmp_path / "f16")
    assert info["lora"]["merged"] is True and info["meta"]["weights_dtype"] == "float16"
    scn = wall_scenario()
    a = TransformerWarmStart.from_checkpoint(tmp_path / "f32").propose(scn)
    b = TransformerWarmStart.from_checkpoint(tmp_path / "f16").propose(scn)
    assert np.max(np.abs(a - b)) < 0.05   # metres, on a 90 m map


def test_shipped_default_loads_and_proposes_for_a_city():
    if not (DEFAULT_CHECKPOINT / "model.safetensors").is_file() or not SOURCE_LIBRARY.is_file():
        pytest.skip("the default checkpoint is not built (python -m arm2air_learn.train all)")
    ws = TransformerWarmStart.from_checkpoint()
    assert TransformerWarmStart.from_checkpoint() is ws          # cached: repeated construction is cheap
    scn = ao.generate_city("downtown", 7)
    relays = ws.propose(scn)
    assert relays.shape == (scn.relays, 3) and _inside(scn, relays)
    assert read_checkpoint_info(DEFAULT_CHECKPOINT)["stage"] == "commft"
    size = sum(p.stat().st_size for p in DEFAULT_CHECKPOINT.iterdir())
    assert size < 6e6


def test_library_is_shipped_and_small():
    if not SOURCE_LIBRARY.is_file():
        pytest.skip("the source library is not built")
    with np.load(SOURCE_LIBRARY, allow_pickle=False) as data:
        assert data["points"].ndim == 3 and data["points"].shape[2] == 3
        assert len(data["points"]) == len(data["n_nodes"]) <= 512


def test_masked_prediction_differs_but_stays_inside(tmp_path):
    model = TransferPlatform(TINY, seed=2)
    save_checkpoint(tmp_path / "ck", model)
    ws = TransformerWarmStart.from_checkpoint(tmp_path / "ck")
    scn = wall_scenario()
    full = ws.predict(scn)
    no_pcd = ws.predict(scn, mask_points=True)
    assert _inside(scn, no_pcd) and not np.allclose(full, no_pcd)


def test_bad_input_names_the_field():
    with pytest.raises(ao.InputError, match="model"):
        TransformerWarmStart("not a model")
