"""Checkpoint I/O: round trip, weights_only refusal of code-carrying pickles, wrong model/config."""

from __future__ import annotations

import os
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


def _flip_in_weights(path: Path, tensor: torch.Tensor) -> None:
    """Flip one bit inside ``tensor``'s stored bytes (torch.save stores them uncompressed)."""
    raw = path.read_bytes()
    needle = tensor.detach().contiguous().numpy().tobytes()
    at = raw.find(needle)
    assert at >= 0 and raw.find(needle, at + 1) < 0, "the weights must be found exactly once"
    flipped = bytearray(raw)
    flipped[at + len(needle) // 2] ^= 0x10
    path.write_bytes(bytes(flipped))


def test_flipped_bytes_in_the_weights_are_refused(tmp_path: Path) -> None:
    torch.manual_seed(3)
    model = TinyModel(TinyConfig(hidden=6))
    path = ckpt.save_checkpoint(tmp_path / "stage1.pt", _payload(model))
    assert ckpt.load_checkpoint(path)["digest"].startswith("sha256:")
    _flip_in_weights(path, model.denoiser.weight)
    torch.load(path, weights_only=True)  # torch itself does not notice
    with pytest.raises(AdmbenchError, match=r"stage1\.pt: checkpoint is corrupt.*sha256") as err:
        ckpt.load_model(path)
    assert "\n" not in str(err.value)


def test_digest_covers_plain_values_and_is_required(tmp_path: Path) -> None:
    model = TinyModel(TinyConfig(hidden=6))
    data = ckpt.load_checkpoint(ckpt.save_checkpoint(tmp_path / "a.pt", _payload(model)))
    assert ckpt.content_digest(data) == data["digest"]
    assert ckpt.content_digest({**data, "step": 8}) != data["digest"]
    assert ckpt.content_digest({**data, "rng": [{"python": {"state": [1, 2, 4]}}]}) != data["digest"]
    stripped = {k: v for k, v in data.items() if k != "digest"}
    torch.save(stripped, tmp_path / "stripped.pt")
    with pytest.raises(AdmbenchError, match="lacks its digest"):
        ckpt.load_checkpoint(tmp_path / "stripped.pt")


def test_format_1_checkpoint_loads_with_a_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    model = TinyModel(TinyConfig(hidden=6))
    old = {"format": ckpt.FORMAT, "format_version": 1, **_payload(model)}
    torch.save(old, tmp_path / "old.pt")
    loaded, _ = ckpt.load_model(tmp_path / "old.pt")
    assert torch.equal(loaded.denoiser.weight, model.denoiser.weight)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "old.pt" in err and "not verified" in err


def test_a_killed_writers_temp_file_is_cleaned_at_the_next_save(tmp_path: Path) -> None:
    import subprocess
    import sys

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    stale = tmp_path / f".stage1.pt.tmp-{int(dead.stdout)}"
    stale.write_bytes(b"")  # what a kill -9 mid-save leaves
    live = tmp_path / f".stage1.pt.tmp-{os.getppid()}"  # a running writer's file stays
    live.write_bytes(b"")
    ckpt.save_checkpoint(tmp_path / "stage1.pt", _payload(TinyModel(TinyConfig())))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["stage1.pt", live.name])

