"""The training loop on a tiny model: determinism, exact resume, stage 2 freezing, optimiser split."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import torch
from torch import nn

import admbench.models.checkpoint as ckpt
from admbench.errors import AdmbenchError
from admbench.training import TrainConfig, read_config_file, train
from admbench.training.optim import CosineDecay, parameter_groups
from tests.helpers.train import FAKE_ZOO, MemoryLoader, make_scenes

TRAIN = make_scenes(10, seed=0)
VAL = make_scenes(4, seed=1)


@pytest.fixture(autouse=True)
def fake_zoo(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ckpt, "_zoo", lambda: FAKE_ZOO)


def _run(out: Path, stage: int = 1, resume: bool = False, **cfg):
    config = {"epochs": 2, "checkpoint_every": 3, "num_threads": 1, **cfg}
    return train(None, out, stage=stage, model="tiny" if stage == 1 else None,
                 init_from=out / "stage1.pt" if stage == 2 and not resume else None, config=config, resume=resume,
                 train_loader=MemoryLoader(TRAIN, batch_size=2, seed=5),
                 val_loader=MemoryLoader(VAL, batch_size=2, shuffle=False))


def _state(path: Path) -> dict[str, torch.Tensor]:
    return ckpt.load_checkpoint(path)["model_state"]


def test_two_identical_runs_give_identical_losses(tmp_path: Path) -> None:
    a, b = _run(tmp_path / "a"), _run(tmp_path / "b")
    assert len(a.losses) == 10 and a.losses == b.losses
    assert all(torch.equal(v, _state(b.checkpoint)[k]) for k, v in _state(a.checkpoint).items())
    assert _run(tmp_path / "c", seed=1).losses != a.losses


@pytest.mark.parametrize("stop", [4, 5, 7])  # mid-epoch, exactly at an epoch end, mid second epoch
def test_resume_gives_the_same_losses_as_an_uninterrupted_run(tmp_path: Path, stop: int) -> None:
    straight = _run(tmp_path / "straight")
    first = _run(tmp_path / "resumed", max_steps=stop)
    assert first.stopped_early and first.step == stop
    second = _run(tmp_path / "resumed", resume=True, max_steps=None)
    assert second.step == 10 and first.losses + second.losses == straight.losses
    a, b = _state(straight.checkpoint), _state(second.checkpoint)
    assert all(torch.equal(v, b[k]) for k, v in a.items())
    rows_a = [json.loads(x) for x in (tmp_path / "straight" / "metrics-stage1.jsonl").read_text().splitlines()]
    rows_b = [json.loads(x) for x in (tmp_path / "resumed" / "metrics-stage1.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows_b] == [0, 1]
    for ra, rb in zip(rows_a, rows_b):
        assert rb["loss"] == pytest.approx(ra["loss"], rel=1e-6) and rb["val_minFDE"] == ra["val_minFDE"]


def test_resume_refuses_a_changed_schedule(tmp_path: Path) -> None:
    _run(tmp_path, max_steps=2)
    with pytest.raises(AdmbenchError, match="cannot change epochs"):
        _run(tmp_path, resume=True, epochs=3)


def test_checkpoint_contents_and_logs(tmp_path: Path) -> None:
    result = _run(tmp_path)
    data = ckpt.load_checkpoint(result.checkpoint, expect_model="tiny", expect_stage=1)
    assert data["step"] == 10 and data["epoch"] == 2 and data["position"] == 0
    assert {"optimizer", "scheduler", "rng", "git_revision", "admbench_version", "train_config"} <= set(data)
    assert result.best_checkpoint == tmp_path / "stage1-best.pt"
    best = ckpt.load_checkpoint(result.best_checkpoint)
    assert best["metrics"]["val_minFDE"] == min(r["val_minFDE"] for r in result.epochs)
    header = (tmp_path / "metrics-stage1.csv").read_text().splitlines()[0].split(",")
    assert {"loss", "lr", "scenes_per_s", "data_time_share", "val_minADE", "val_minFDE", "val_MR"} <= set(header)
    doc = json.loads((tmp_path / "config.json").read_text())["stage1"]
    assert doc["model"] == "tiny" and doc["train"]["epochs"] == 2 and "git_revision" in doc["provenance"]
    assert "torch" in doc["versions"]
    assert result.epochs[-1]["lr"] == pytest.approx(0.0)  # cosine reaches 0 at the planned end


def test_stage2_freezes_the_denoiser_and_writes_next_to_stage1(tmp_path: Path) -> None:
    _run(tmp_path, epochs=1)
    s1 = _state(tmp_path / "stage1.pt")
    r2 = train(None, None, stage=2, init_from=tmp_path / "stage1.pt",
               config={"epochs": 1, "num_threads": 1},
               train_loader=MemoryLoader(TRAIN, batch_size=2, seed=5), val_loader=None)
    assert r2.checkpoint == tmp_path / "stage2.pt" and r2.step == 5
    s2 = _state(r2.checkpoint)
    assert all(torch.equal(s1[k], s2[k]) for k in s1 if k.startswith("denoiser."))
    assert not all(torch.equal(s1[k], s2[k]) for k in s1 if k.startswith("estimator."))
    assert not torch.equal(s1["encoder.0.weight"], s2["encoder.0.weight"])
    # the encoder-freezing switch is a [model] option layered over the stage-1 config
    r3 = train(None, tmp_path / "frozen", stage=2, init_from=tmp_path / "stage1.pt",
               model_config={"freeze_encoder": True}, config={"epochs": 1, "num_threads": 1},
               train_loader=MemoryLoader(TRAIN, batch_size=2, seed=5))
    s3 = _state(r3.checkpoint)
    assert torch.equal(s1["encoder.0.weight"], s3["encoder.0.weight"])
    with pytest.raises(AdmbenchError, match="expected stage 1"):
        train(None, tmp_path / "x", stage=2, init_from=r2.checkpoint, train_loader=MemoryLoader(TRAIN, 2))
    with pytest.raises(AdmbenchError, match="needs --from"):
        train(None, tmp_path / "y", stage=2, train_loader=MemoryLoader(TRAIN, 2))


def test_weight_decay_split_follows_hivt() -> None:
    class M(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lin = nn.Linear(4, 4)
            self.norm = nn.LayerNorm(4)
            self.emb = nn.Embedding(3, 4)
            self.attn = nn.MultiheadAttention(4, 2)
            self.gru = nn.GRU(4, 4)
            self.token = nn.Parameter(torch.zeros(4))

    m = M()
    decay, no_decay = parameter_groups(m, m.parameters(), 1e-4)
    names = {id(p): n for n, p in m.named_parameters()}
    assert sorted(names[id(p)] for p in decay["params"]) == sorted(
        ["lin.weight", "attn.in_proj_weight", "attn.out_proj.weight", "gru.weight_ih_l0", "gru.weight_hh_l0"])
    assert decay["weight_decay"] == 1e-4 and no_decay["weight_decay"] == 0.0
    assert {"token", "norm.weight", "emb.weight", "lin.bias", "attn.in_proj_bias"} <= {
        names[id(p)] for p in no_decay["params"]}
    sched = CosineDecay(10)
    assert sched(0) == 1.0 and sched(5) == pytest.approx(0.5) and sched(10) == pytest.approx(0.0)


def test_config_file_and_errors(tmp_path: Path) -> None:
    toml = tmp_path / "run.toml"
    toml.write_text('[model]\nhidden = 12\n\n[train]\nepochs = 1\nlr = 1e-3\n')
    model, tcfg = read_config_file(toml)
    assert model == {"hidden": 12} and TrainConfig.from_dict(tcfg).lr == 1e-3
    toml.write_text("[train]\nepoch = 1\n")
    with pytest.raises(AdmbenchError, match="unknown .train. setting.*epoch"):
        read_config_file(toml)
    toml.write_text("[optim]\n")
    with pytest.raises(AdmbenchError, match="unknown section"):
        read_config_file(toml)
    with pytest.raises(AdmbenchError, match="must be 1 or 2"):
        train(None, tmp_path, stage=3)
    with pytest.raises(AdmbenchError, match="shard directory not found"):
        train(tmp_path / "nope", tmp_path)


TINY_ADM = """[model]
hidden = 16
num_heads = 2
num_temporal_layers = 1
num_global_layers = 1
denoiser_layers = 1
denoiser_heads = 2
estimator_enc_width = 16
estimator_dec_width = 16

[train]
epochs = 1
batch_size = 3
val_scenes = 3
num_threads = 1
"""


@pytest.fixture(scope="module")
def zoo_shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six train and three val scenes in a shard directory with its manifest."""
    from admbench.shards.write import write_shard_set

    shards = tmp_path_factory.mktemp("shards")
    val = make_scenes(3, seed=3)
    for s in val:
        s.split = "val"
    write_shard_set(shards, {"train": make_scenes(6, seed=2), "val": val}, radius=50.0)
    return shards


def _real_zoo(monkeypatch: pytest.MonkeyPatch):  # noqa: ANN202 - the zoo module
    zoo = pytest.importorskip("admbench.models.zoo")
    monkeypatch.setattr(ckpt, "_zoo", lambda: zoo)
    return zoo


def test_real_adm_resumes_exactly(tmp_path: Path, zoo_shards: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The zoo's ADM draws its diffusion noise from the global RNG, which checkpoints carry."""
    import tomllib

    _real_zoo(monkeypatch)
    model_cfg = tomllib.loads(TINY_ADM)["model"]
    cfg = {"epochs": 1, "batch_size": 2, "val_split": None, "num_threads": 1}
    straight = train(zoo_shards, tmp_path / "a", model="adm", model_config=model_cfg, config=cfg)
    first = train(zoo_shards, tmp_path / "b", model="adm", model_config=model_cfg, config={**cfg, "max_steps": 1})
    second = train(zoo_shards, tmp_path / "b", resume=True, config={"max_steps": None})
    assert len(straight.losses) == 3 and first.losses + second.losses == straight.losses


def test_cli_trains_zoo_models_on_shards(tmp_path: Path, zoo_shards: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The real zoo and SceneLoader: adm stage 1 -> stage 2 -> load_model, and hivt in one stage."""
    from click.testing import CliRunner

    from admbench.cli import cli

    _real_zoo(monkeypatch)
    shards = zoo_shards
    (tmp_path / "tiny.toml").write_text(TINY_ADM)
    run = tmp_path / "run"
    runner = CliRunner()
    res = runner.invoke(cli, ["train", "--stage", "1", "--shards", str(shards), "--out", str(run),
                              "--config", str(tmp_path / "tiny.toml"), "--seed", "1"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert "wrote" in res.output and (run / "stage1-best.pt").exists()
    res = runner.invoke(cli, ["train", "--stage", "2", "--shards", str(shards), "--from", str(run / "stage1.pt"),
                              "--config", str(tmp_path / "tiny.toml")])
    assert res.exit_code == 0, res.output + repr(res.exception)
    model, meta = ckpt.load_model(run / "stage2.pt")
    assert meta["model_name"] == "adm" and meta["stage"] == 2 and model.config.hidden == 16
    s1 = ckpt.load_checkpoint(run / "stage1.pt")["model_state"]
    assert all(torch.equal(v, meta["model_state"][k]) for k, v in s1.items() if k.startswith("denoiser."))
    assert json.loads((run / "config.json").read_text()).keys() == {"stage1", "stage2"}
    (tmp_path / "hivt.toml").write_text(TINY_ADM.split("denoiser_layers")[0] + "\n[train]\nepochs = 1\nbatch_size = 3\n")
    res = runner.invoke(cli, ["train", "--model", "hivt", "--shards", str(shards), "--out", str(tmp_path / "hivt"),
                              "--config", str(tmp_path / "hivt.toml"), "--val-split", "none"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert ckpt.load_checkpoint(tmp_path / "hivt" / "stage1.pt", expect_model="hivt")["step"] == 2
    res = runner.invoke(cli, ["train", "--model", "hivt", "--stage", "2", "--shards", str(shards),
                              "--from", str(tmp_path / "hivt" / "stage1.pt")])
    assert res.exit_code == 2 and res.output.startswith("admbench: error: ") and "stage" in res.output, res.output


def test_bf16_autocast_trains(tmp_path: Path) -> None:
    result = _run(tmp_path, epochs=1, bf16=True)
    assert len(result.losses) == 5 and all(torch.isfinite(torch.tensor(result.losses)))


def test_a_second_training_of_the_same_stage_is_refused(tmp_path: Path) -> None:
    import fcntl

    with open(tmp_path / ".stage1.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(AdmbenchError, match="is writing here"):
            _run(tmp_path, epochs=1)
    assert _run(tmp_path, epochs=1).step == 5


def test_bench_train_reports_throughput(tmp_path: Path, zoo_shards: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from click.testing import CliRunner

    from admbench.cli import cli

    _real_zoo(monkeypatch)
    res = CliRunner().invoke(cli, ["bench", "train", "--shards", str(zoo_shards), "--hidden", "8,16", "--steps", "1",
                                   "--warmup", "0", "--batch-size", "3", "--out", str(tmp_path / "b.json")])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert "| adm | 8 |" in res.output and "| adm | 16 |" in res.output and "machine: cpu" in res.output
    rows = json.loads((tmp_path / "b.json").read_text())["results"]
    assert all(r["scenes_per_s"] > 0 and 0 <= r["data_share"] < 1 for r in rows)


def test_bench_train_floor(tmp_path: Path, zoo_shards: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``--floor`` adds one step's matrix products and draws replayed alone and the scenes/s ceiling they set
    (admbench.bench.floor; tests/test_bench_floor.py checks the recording and replay)."""
    from click.testing import CliRunner

    from admbench.cli import cli

    _real_zoo(monkeypatch)
    res = CliRunner().invoke(cli, ["bench", "train", "--shards", str(zoo_shards), "--hidden", "8", "--steps", "1",
                                   "--warmup", "0", "--batch-size", "3", "--floor", "--out", str(tmp_path / "b.json")])
    assert res.exit_code == 0, res.output + repr(res.exception)
    (row,) = json.loads((tmp_path / "b.json").read_text())["results"]
    fl = row["floor"]
    assert fl["products"] > 0 and fl["gmac"] > 0 and fl["replay_ms"] > 0 and fl["step_scenes"] == 3
    assert fl["draws"] > 0 and fl["draw_ms"] > 0  # dropout's masks in training mode
    assert fl["scenes_per_s_ceiling"] == pytest.approx(fl["step_scenes"] / (fl["floor_ms"] / 1e3))
    assert f"ceiling {fl['scenes_per_s_ceiling']:.2f} scenes/s" in res.output


def test_non_finite_loss_stops_before_the_update(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tests.helpers.train import TinyModel

    calls = {"n": 0}
    original = TinyModel.losses

    def losses(self, batch, stage):  # noqa: ANN001, ANN202
        calls["n"] += 1
        out = original(self, batch, stage)
        return {**out, "loss": out["loss"] * float("nan")} if calls["n"] == 4 else out

    monkeypatch.setattr(TinyModel, "losses", losses)
    with pytest.raises(AdmbenchError, match="loss became nan at step 4"):
        _run(tmp_path, checkpoint_every=3)
    assert ckpt.load_checkpoint(tmp_path / "stage1.pt")["step"] == 3


def test_a_fresh_run_replaces_the_stage_record(tmp_path: Path) -> None:
    _run(tmp_path, epochs=1)
    again = _run(tmp_path, epochs=2, max_steps=2)  # not resumed: starts over, never reaches an epoch end
    assert again.step == 2 and not (tmp_path / "stage1-best.pt").exists()
    assert (tmp_path / "metrics-stage1.jsonl").read_text() == ""


def test_non_finite_validation_metrics_stop_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A model whose validation forecasts are NaN has diverged: one line naming the run, and no
    epoch checkpoint or -best checkpoint built on a NaN (the last good one stays)."""
    from admbench.training import loop

    monkeypatch.setattr(loop, "validate", lambda *a, **k: {"val_minADE": float("nan"), "val_minFDE": float("nan"),
                                                           "val_MR": 0.5, "val_scenes": 4})
    with pytest.raises(AdmbenchError) as err:
        _run(tmp_path, epochs=1, checkpoint_every=0)
    assert re.fullmatch(rf"{re.escape(str(tmp_path))}: validation val_minADE, val_minFDE not finite at epoch 0 "
                        r"\(step \d+\): the model diverged; lower --lr or check the data", str(err.value))
    assert not (tmp_path / "stage1-best.pt").exists()
