"""``train --logger``: TensorBoard events hold exactly the JSONL's numbers; csv and none as documented."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import admbench.models.checkpoint as ckpt
from admbench.training import train
from admbench.training.tb_log import tb_dir
from tests.helpers.train import FAKE_ZOO, MemoryLoader, make_scenes

pytest.importorskip("tensorboard")

TRAIN = make_scenes(10, seed=0)
VAL = make_scenes(4, seed=1)


@pytest.fixture(autouse=True)
def fake_zoo(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ckpt, "_zoo", lambda: FAKE_ZOO)


def _run(out: Path, resume: bool = False, **cfg):
    config = {"epochs": 2, "checkpoint_every": 3, "num_threads": 1, "logger": "tensorboard", **cfg}
    return train(None, out, stage=1, model="tiny", config=config, resume=resume,
                 train_loader=MemoryLoader(TRAIN, batch_size=2, seed=5),
                 val_loader=MemoryLoader(VAL, batch_size=2, shuffle=False))


def _series(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(step, value), ...] as TensorBoard's own event reader returns them."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.util.tensor_util import make_ndarray

    acc = EventAccumulator(str(folder), size_guidance={"tensors": 0, "scalars": 0})
    acc.Reload()
    return {tag: [(e.step, float(make_ndarray(e.tensor_proto))) for e in acc.Tensors(tag)]
            for tag in acc.Tags()["tensors"]}


def _events(folder: Path) -> dict[str, dict[int, float]]:
    """tag -> {step: value}; a step logged twice is a failure."""
    out = {}
    for tag, series in _series(folder).items():
        steps = [s for s, _ in series]
        assert len(steps) == len(set(steps)), f"{tag} logged a step twice: {steps}"
        out[tag] = dict(series)
    return out


def _rows(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics-stage1.jsonl").read_text().splitlines()]


def test_every_jsonl_scalar_is_in_the_events_with_its_value(tmp_path: Path) -> None:
    result = _run(tmp_path / "run")
    events = _events(tb_dir(tmp_path / "run", 1))
    rows = _rows(tmp_path / "run")
    assert [r["epoch"] for r in rows] == [0, 1]
    checked = 0
    for row in rows:
        for key, value in row.items():
            if key == "step" or not isinstance(value, int | float):
                continue
            assert events[f"epoch/{key}"][row["step"]] == value, key  # float64: bit for bit
            checked += 1
    assert {"epoch/loss", "epoch/lr", "epoch/val_minFDE", "epoch/epoch_time_s", "epoch/scenes_per_s"} <= set(events)
    assert checked >= 2 * 10
    assert events["train/loss"] == {i + 1: v for i, v in enumerate(result.losses)}
    lrs = events["train/lr"]
    assert sorted(lrs) == list(range(1, 11)) and lrs[1] == pytest.approx(5e-4) and lrs[10] < lrs[1]
    assert (tmp_path / "run" / "metrics-stage1.csv").exists()


def test_resume_purges_what_the_killed_run_logged_after_its_checkpoint(tmp_path: Path) -> None:
    import shutil

    straight = _run(tmp_path / "straight")
    run = tmp_path / "resumed"
    _run(run, max_steps=4)
    shutil.copy(run / "stage1.pt", tmp_path / "step4.pt")
    _run(run, resume=True, max_steps=None)  # logs steps 5-10 and both epochs, then "dies" ...
    shutil.copy(tmp_path / "step4.pt", run / "stage1.pt")  # ... with its last checkpoint at step 4
    second = _run(run, resume=True, max_steps=None)
    assert second.step == 10
    a, b = _events(tb_dir(tmp_path / "straight", 1)), _events(tb_dir(tmp_path / "resumed", 1))
    assert sorted(b["train/loss"]) == list(range(1, 11))
    assert b["train/loss"] == a["train/loss"] == {i + 1: v for i, v in enumerate(straight.losses)}
    assert sorted(b["epoch/loss"]) == sorted(a["epoch/loss"])


def test_a_fresh_run_replaces_the_stage_events(tmp_path: Path) -> None:
    _run(tmp_path / "run")
    _run(tmp_path / "run", epochs=1)
    assert sorted(_events(tb_dir(tmp_path / "run", 1))["train/loss"]) == list(range(1, 6))


def test_csv_and_none_write_no_events(tmp_path: Path) -> None:
    _run(tmp_path / "csv", logger="csv")
    _run(tmp_path / "none", logger="none")
    assert not (tmp_path / "csv" / "tb").exists() and not (tmp_path / "none" / "tb").exists()
    assert (tmp_path / "csv" / "metrics-stage1.csv").exists()
    assert not (tmp_path / "none" / "metrics-stage1.csv").exists()
    assert len(_rows(tmp_path / "none")) == 2


def test_cli_flag_is_checked(tmp_path: Path) -> None:
    from admbench.errors import AdmbenchError

    with pytest.raises(AdmbenchError, match="train.logger must be"):
        _run(tmp_path / "bad", logger="wandb")


def test_train_command_logs_to_tensorboard(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from click.testing import CliRunner

    import admbench.models.zoo as zoo
    from admbench.cli import cli
    from admbench.shards.write import write_shard_set

    monkeypatch.setattr(ckpt, "_zoo", lambda: zoo)
    (tmp_path / "small.toml").write_text("[model]\nhidden = 16\nnum_heads = 2\nnum_temporal_layers = 1\n"
                                         "num_global_layers = 1\n")

    assert "--logger [csv|tensorboard|none]" in CliRunner().invoke(cli, ["train", "--help"]).output
    val = make_scenes(3, seed=3)
    for s in val:
        s.split = "val"
    write_shard_set(tmp_path / "shards", {"train": make_scenes(6, seed=2), "val": val}, radius=50.0)
    res = CliRunner().invoke(cli, ["train", "--model", "hivt", "--config", str(tmp_path / "small.toml"), "--shards",
                                   str(tmp_path / "shards"), "--out", str(tmp_path / "run"), "--epochs", "1",
                                   "--batch-size", "2", "--num-threads", "1", "--logger", "tensorboard"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    events = _events(tb_dir(tmp_path / "run", 1))
    (row,) = _rows(tmp_path / "run")
    assert sorted(events["train/loss"]) == [1, 2, 3] and events["epoch/val_minFDE"] == {3: row["val_minFDE"]}
    assert CliRunner().invoke(cli, ["train", "--model", "hivt", "--shards", str(tmp_path / "shards"), "--out",
                                    str(tmp_path / "bad"), "--logger", "wandb"]).exit_code == 2


def test_without_tensorboard_nothing_in_the_run_changes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from admbench.errors import AdmbenchError

    _run(tmp_path / "run", logger="csv")
    before = {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir() if p.is_file()}
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails as if not installed
    with pytest.raises(AdmbenchError, match=r"pip install 'admbench\[tensorboard\]'"):
        _run(tmp_path / "run")
    assert {p.name: p.read_bytes() for p in (tmp_path / "run").iterdir() if p.is_file()} == before
