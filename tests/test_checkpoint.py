"""Checkpoint I/O: round trip, weights_only refusal of code-carrying pickles, wrong model/config."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import admbench.models.checkpoint as ckpt
from admbench.errors import AdmbenchError
from tests.helpers.train import FAKE_ZOO, TinyConfig, TinyModel


@pytest.fixture(autouse=True)
def fake_zoo(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ckpt, "_zoo", lambda: FAKE_ZOO)


def _payload(model: TinyModel, stage: int = 1) -> dict:
    return {"model_name": model.name, "model_config": ckpt.model_config_dict(model),
            "model_state": model.state_dict(), "stage": stage, "step": 7,
            "rng": [{"torch": torch.get_rng_state(), "python": {"state": [1, 2, 3], "gauss": None}}]}


def test_round_trip_and_load_model(tmp_path: Path) -> None:
    model = TinyModel(TinyConfig(hidden=6))
    path = ckpt.save_checkpoint(tmp_path / "run" / "stage1.pt", _payload(model))
    assert [p.name for p in path.parent.iterdir()] == ["stage1.pt"]  # no temp file left behind
    data = ckpt.load_checkpoint(path, expect_model="tiny", expect_stage=1)
    assert data["step"] == 7 and data["format"] == ckpt.FORMAT
    loaded, meta = ckpt.load_model(path)
    assert isinstance(loaded, TinyModel) and loaded.config == TinyConfig(hidden=6) and not loaded.training
    for k, v in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[k], v)
    assert meta["model_config"]["hidden"] == 6


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):  # unpickling would create the marker file
        return (open, (str(self.marker), "w"))


def test_malicious_pickle_is_refused_not_run(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"format": ckpt.FORMAT, "model_state": {"w": _Evil(marker)}}, path)
    with pytest.raises(AdmbenchError, match="refused"):
        ckpt.load_checkpoint(path)
    with pytest.raises(AdmbenchError, match="refused"):
        ckpt.load_model(path)
    assert not marker.exists()


def test_wrong_model_stage_and_state_are_refused(tmp_path: Path) -> None:
    model = TinyModel(TinyConfig(hidden=6))
    path = ckpt.save_checkpoint(tmp_path / "stage1.pt", _payload(model))
    with pytest.raises(AdmbenchError, match="model 'tiny', expected 'adm'"):
        ckpt.load_checkpoint(path, expect_model="adm")
    with pytest.raises(AdmbenchError, match="expected stage 2"):
        ckpt.load_checkpoint(path, expect_stage=2)
    bad = _payload(model)
    bad["model_config"] = {"hidden": 9}  # weights of hidden 6 under a hidden-9 config
    ckpt.save_checkpoint(tmp_path / "mismatch.pt", bad)
    with pytest.raises(AdmbenchError, match="do not fit"):
        ckpt.load_model(tmp_path / "mismatch.pt")
    other = _payload(model)
    other["model_name"] = "not-in-zoo"
    ckpt.save_checkpoint(tmp_path / "other.pt", other)
    with pytest.raises(AdmbenchError, match="unknown model"):
        ckpt.load_model(tmp_path / "other.pt")


def test_not_a_checkpoint(tmp_path: Path) -> None:
    (tmp_path / "junk.pt").write_bytes(b"not a zip")
    with pytest.raises(AdmbenchError, match="not a readable checkpoint"):
        ckpt.load_checkpoint(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "plain.pt")
    with pytest.raises(AdmbenchError, match="not an admbench checkpoint"):
        ckpt.load_checkpoint(tmp_path / "plain.pt")
    with pytest.raises(AdmbenchError, match="not found"):
        ckpt.load_checkpoint(tmp_path / "missing.pt")
