"""admbench's HiVT-style model against HiVT's own code, and the import of HiVT's checkpoints.

The parity test loads weights named as HiVT's state_dict names them through the weight map and
compares the forecasts, the training loss and every gradient on the five real forecasting_sample
scenes with what HiVT's code computed from the same weights (``tests/data/hivt_parity.npz``, see
:mod:`tests.helpers.hivt_parity`). The import tests write Lightning-style checkpoints here.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from torch import nn

from admbench.cli import cli
from admbench.data.batch import collate
from admbench.errors import AdmbenchError
from admbench.models.checkpoint import load_model
from admbench.models.config import HiVTConfig
from admbench.models.hivt import HiVTModel
from admbench.models.hivt_import import admbench_name, convert_state, hivt_config
from admbench.models.layers import init_weights
from tests.helpers.hivt_parity import HEADS, PATH, hivt_weights, sample_scenes

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def reference() -> dict:
    with np.load(PATH) as f:
        return {k: f[k] for k in f.files}


def run_cli(args: list[str]):  # noqa: ANN201 - click's Result
    return CliRunner().invoke(cli, args)


def hivt_state(reference: dict) -> dict[str, torch.Tensor]:
    names = json.loads(str(reference["names"]))
    shapes = [tuple(s) for s in json.loads(str(reference["shapes"]))]
    return hivt_weights(names, shapes)


def test_every_hivt_tensor_has_one_place(reference) -> None:
    """The map is one to one onto admbench's model: no HiVT tensor unplaced, no parameter left out."""
    state = hivt_state(reference)
    model = HiVTModel(hivt_config(state, {"num_heads": HEADS}))
    targets = [admbench_name(k) for k in state]
    assert None not in targets and len(set(targets)) == len(targets)
    assert set(targets) == set(model.state_dict())


@pytest.mark.realdata
def test_outputs_and_gradients_equal_hivts_code(reference, real_root) -> None:
    scenes = sample_scenes(real_root)
    assert [s.seq_id for s in scenes] == reference["seq_ids"].tolist()
    batch = collate(scenes)
    assert batch.num_actors == int(reference["num_actors"])
    state = hivt_state(reference)
    model = HiVTModel(hivt_config(state, {"num_heads": HEADS}))
    model.load_state_dict(convert_state(state, model.state_dict()))
    model.eval()  # no dropout; gradients still flow
    out = model.losses(batch)
    out["loss"].backward()
    assert abs(float(out["loss"].detach()) - float(reference["loss"])) <= 1e-5
    with torch.no_grad():
        loc, scale, pi = model(batch)
    rows = torch.from_numpy(reference["rows"])
    np.testing.assert_allclose(loc[rows].numpy(), reference["loc"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(scale[rows].numpy(), reference["scale"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(pi.numpy(), reference["pi"], rtol=0, atol=1e-5)
    params = dict(model.named_parameters())
    names = [k for k in reference if k.startswith("grad/")]
    assert len(names) == len(params)
    for key in names:
        grad = params[admbench_name(key.removeprefix("grad/"))].grad
        want = reference[key]
        np.testing.assert_allclose(grad.numpy().reshape(want.shape), want, rtol=0, atol=1e-5, err_msg=key)
    # the inference fast path (biases folded, CLS row only) gives the same forecasts
    f = model.predict(batch)
    np.testing.assert_allclose(f.trajectories.numpy(), loc[batch.agent_index].numpy(), rtol=0, atol=1e-5)


def lightning_checkpoint(reference: dict, tmp_path, **extra) -> object:
    state = hivt_state(reference)
    state["local_encoder.temporal_encoder.attn_mask"] = torch.zeros(21, 21)
    data = {"epoch": 63, "global_step": 411903, "pytorch-lightning_version": "1.5.2", "state_dict": state,
            "optimizer_states": [{"state": {0: {"step": torch.tensor(1.0), "exp_avg": torch.zeros(3)}},
                                  "param_groups": [{"lr": 1e-6, "weight_decay": 1e-4, "params": [0]}]}],
            "lr_schedulers": [{"T_max": 64, "eta_min": 0.0, "last_epoch": 63}], "hparams_name": "kwargs",
            "callbacks": {"ModelCheckpoint{'monitor': 'val_minFDE', 'mode': 'min'}": {
                "best_model_score": torch.tensor(0.969), "best_model_path": "/ckpt/epoch=63.ckpt"}},
            "hyper_parameters": {"embed_dim": 16, "num_heads": HEADS, "local_radius": 50, "dropout": 0.1,
                                 "root": "/data", "lr": 5e-4}, **extra}
    path = tmp_path / "epoch=63-step=411903.ckpt"
    torch.save(data, path)
    return path


def test_import_hivt_writes_an_admbench_checkpoint(reference, tmp_path) -> None:
    src = lightning_checkpoint(reference, tmp_path)
    out = tmp_path / "hivt.pt"
    result = run_cli(["models", "import-hivt", str(src), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "hidden 16, 8 heads, 6 modes" in result.output
    model, data = load_model(out, expect_model="hivt")
    assert data["step"] == 411903 and data["epoch"] == 63 and data["imported_from"]["format"] == "hivt"
    state = hivt_state(reference)
    for key, value in state.items():
        mine = model.state_dict()[admbench_name(key)]
        assert torch.equal(mine, value.reshape(mine.shape)), key


def test_import_hivt_refuses_other_files(reference, tmp_path) -> None:
    state = hivt_state(reference)
    wrong = dict(state)
    wrong["decoder.pi.0.weight"] = torch.zeros(3, 3)
    path = lightning_checkpoint(reference, tmp_path)
    cases = {"shape": {"state_dict": wrong}, "missing": {"state_dict": {k: v for k, v in state.items()
                                                                      if k != "decoder.pi.6.bias"}},
             "extra": {"state_dict": {**state, "decoder.gru.weight_ih_l0": torch.zeros(2, 2)}}}
    for name, override in cases.items():
        bad = tmp_path / f"{name}.ckpt"
        torch.save({**torch.load(path, weights_only=True), **override}, bad)
        result = run_cli(["models", "import-hivt", str(bad), "--out", str(tmp_path / f"{name}.pt")])
        assert result.exit_code == 2, (name, result.output)
        assert str(bad) in result.output and "Traceback" not in result.output
        assert len(result.output.strip().splitlines()) == 1
        assert not (tmp_path / f"{name}.pt").exists()
    adm = tmp_path / "adm.ckpt"
    torch.save({"state_dict": {"encoder.bos_token": torch.zeros(20, 16)}}, adm)
    result = run_cli(["models", "import-hivt", str(adm), "--out", str(tmp_path / "x.pt")])
    assert result.exit_code == 2 and "not a HiVT checkpoint" in result.output


def test_import_refuses_pickled_objects(reference, tmp_path) -> None:
    """A checkpoint that names a callable is refused by the weights_only reader, never run."""
    path = lightning_checkpoint(reference, tmp_path, callbacks={"cb": nn.Identity()})
    result = run_cli(["models", "import-hivt", str(path), "--out", str(tmp_path / "x.pt")])
    assert result.exit_code == 2 and "refused to load" in result.output


def test_hivt_config_reads_sizes_from_the_weights(reference) -> None:
    state = hivt_state(reference)
    c = hivt_config(state, {"num_heads": 4, "local_radius": 30.0})
    assert (c.hidden, c.num_heads, c.radius, c.num_temporal_layers, c.num_global_layers) == (16, 4, 30.0, 4, 3)
    assert (c.num_modes, c.num_history, c.num_future) == (6, 20, 30)
    with pytest.raises(AdmbenchError, match="embed_dim"):
        hivt_config(state, {"embed_dim": 64})


def test_attention_init_follows_hivts_rule() -> None:
    """in_proj drawn U(-b, b) with b = sqrt(6 / 2D) (HiVT's bound; PyTorch's default is sqrt(2) narrower),
    out_proj xavier, biases zero, across the encoder's temporal layers and the HiVT model."""
    torch.manual_seed(0)
    model = HiVTModel(HiVTConfig())
    attn = [m for m in model.modules() if isinstance(m, nn.MultiheadAttention)]
    assert len(attn) == 4
    bound = math.sqrt(6.0 / 256)
    w = torch.cat([m.in_proj_weight.detach().flatten() for m in attn])
    assert float(w.abs().max()) <= bound and float(w.abs().max()) > 0.99 * bound
    assert abs(float(w.std()) - bound / math.sqrt(3)) < 0.01 * bound
    for m in attn:
        assert not m.in_proj_bias.detach().any() and not m.out_proj.bias.detach().any()
    single = nn.MultiheadAttention(128, 8)
    default_max = float(single.in_proj_weight.detach().abs().max())
    init_weights(single)
    assert float(single.in_proj_weight.detach().abs().max()) > 1.3 * default_max


def test_adms_encoder_gets_the_same_rule() -> None:
    from admbench.models.zoo import build_model

    torch.manual_seed(1)
    adm = build_model("adm", {"hidden": 32, "num_heads": 4, "denoiser_heads": 4})
    bound = math.sqrt(6.0 / 64)
    for m in adm.encoder.modules():
        if isinstance(m, nn.MultiheadAttention):
            w = m.in_proj_weight.detach()
            assert 0.97 * bound < float(w.abs().max()) <= bound
