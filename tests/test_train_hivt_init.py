"""HiVT's per-epoch cosine schedule, and stage 1 starting its encoder from an imported HiVT."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

import admbench.models.checkpoint as ckpt
from admbench.cli import cli
from admbench.errors import AdmbenchError
from admbench.training import TrainConfig, train
from admbench.training.optim import EpochCosineDecay, cosine_schedule
from tests.helpers.hivt_parity import HEADS, PATH, hivt_weights
from tests.helpers.train import make_scenes

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.filterwarnings(r"ignore:Detected call of `lr_scheduler.step\(\)`")
def test_cosine_epoch_is_hivts_cosine_annealing_per_epoch() -> None:
    """Step by step, the learning rate equals torch's CosineAnnealingLR(T_max=epochs) stepped at epoch ends."""
    epochs, spe, lr = 5, 7, 5e-4
    a = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=lr)
    b = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=lr)
    mine = cosine_schedule(a, epochs * spe, spe, "cosine-epoch")
    hivt = torch.optim.lr_scheduler.CosineAnnealingLR(b, T_max=epochs, eta_min=0.0)
    for step in range(epochs * spe):
        assert math.isclose(a.param_groups[0]["lr"], b.param_groups[0]["lr"], rel_tol=1e-12, abs_tol=1e-15), step
        mine.step()
        if (step + 1) % spe == 0:
            hivt.step()
    assert EpochCosineDecay(4, 3)(0) == EpochCosineDecay(4, 3)(2) == 1.0
    assert math.isclose(EpochCosineDecay(4, 3)(6), 0.5)
    per_step = cosine_schedule(torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=1.0), 10)
    per_step.step()
    assert per_step.get_last_lr()[0] < 1.0  # the default still moves every step


def test_lr_schedule_is_checked() -> None:
    with pytest.raises(AdmbenchError, match="lr_schedule"):
        TrainConfig(lr_schedule="linear").check()
    TrainConfig(lr_schedule="cosine-epoch").check()


@pytest.fixture(scope="module")
def shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from admbench.shards.write import write_shard_set

    out = tmp_path_factory.mktemp("shards")
    write_shard_set(out, {"train": make_scenes(4, seed=2)}, radius=50.0)
    return out


@pytest.fixture(scope="module")
def imported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """HiVT's fixture weights (hidden 16, 8 heads) written by ``models import-hivt``."""
    import json

    import numpy as np

    with np.load(PATH) as f:
        names, shapes = json.loads(str(f["names"])), [tuple(s) for s in json.loads(str(f["shapes"]))]
    tmp = tmp_path_factory.mktemp("hivt")
    torch.save({"state_dict": hivt_weights(names, shapes), "hyper_parameters": {"num_heads": HEADS}},
               tmp / "hivt.ckpt")
    res = CliRunner().invoke(cli, ["models", "import-hivt", str(tmp / "hivt.ckpt"), "--out", str(tmp / "hivt.pt")])
    assert res.exit_code == 0, res.output
    return tmp / "hivt.pt"


def test_stage1_starts_adms_encoder_from_an_imported_hivt(tmp_path: Path, shards: Path, imported: Path) -> None:
    small = {"denoiser_layers": 1, "denoiser_heads": 2, "estimator_enc_width": 16, "estimator_dec_width": 16}
    cfg = {"epochs": 1, "batch_size": 2, "val_split": None, "num_threads": 1, "max_steps": 1, "lr": 1e-12}
    result = train(shards, tmp_path / "run", model="adm", model_config=small, init_encoder_from=imported, config=cfg)
    data = ckpt.load_checkpoint(result.checkpoint)
    assert data["init_encoder_from"] == str(imported)
    assert data["model_config"]["hidden"] == 16 and data["model_config"]["num_heads"] == HEADS
    source = ckpt.load_checkpoint(imported)["model_state"]
    for key, value in source.items():
        if key.startswith("encoder."):
            assert torch.allclose(data["model_state"][key], value, atol=1e-9), key
    with pytest.raises(AdmbenchError, match="hidden 32"):
        train(shards, tmp_path / "clash", model="adm", model_config={**small, "hidden": 32},
              init_encoder_from=imported, config=cfg)
    res = CliRunner().invoke(cli, ["train", "--stage", "2", "--shards", str(shards), "--from", str(result.checkpoint),
                                   "--init-encoder-from", str(imported)])
    assert res.exit_code == 2 and "--init-encoder-from" in res.output, res.output
