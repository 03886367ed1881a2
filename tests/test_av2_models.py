"""Models, training, eval, submit, tables and render on Argoverse 2 shards (50 observed + 60 future).

The data is the synthetic AV2 city (``synth --format av2``) converted to AV2 shards: a few scenes,
so every test here is small; the models are test-sized (tests/helpers/zoo.py).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from admbench.convert.convert import ConvertOptions, convert
from admbench.data.reader import SceneLoader
from admbench.datasets.synth import write_synthetic_root
from admbench.errors import AdmbenchError
from admbench.models.checkpoint import load_model, model_config_dict, save_checkpoint
from admbench.models.zoo import MODEL_NAMES, build_model
from admbench.scene.spec import ARGOVERSE2
from admbench.shards.shardset import ShardSet
from admbench.training.loop import train
from tests.helpers.cli import admbench_in_process, assert_user_error
from tests.helpers.zoo import small_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")
H, F = ARGOVERSE2.num_history, ARGOVERSE2.num_future
TRAIN = {"epochs": 1, "batch_size": 4, "max_steps": 2, "val_scenes": 4, "progress": False, "device": "cpu"}


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> Path:
    """AV2 shards of a 16-scene synthetic city (train / val / test)."""
    base = tmp_path_factory.mktemp("av2models")
    write_synthetic_root(base / "root", 16, seed=3, fmt="av2")
    convert([base / "root"], None, base / "shards", ConvertOptions(dataset="av2", progress=False, formats=("parquet",)))
    return base / "shards"


@pytest.fixture(scope="module")
def adm_run(shards: Path, tmp_path_factory) -> Path:
    """ADM trained 2 steps per stage on the AV2 shards, lengths not given: they come from the shards."""
    run = tmp_path_factory.mktemp("av2run")
    cfg = {**small_config("adm"), "stage1_nll_max_t": 25}
    train(shards, run, stage=1, model="adm", model_config=cfg, config=TRAIN)
    train(shards, run, stage=2, init_from=run / "stage1.pt", config=TRAIN)
    return run


def _batch(shards: Path, split: str = "val"):
    return next(iter(SceneLoader(shards, split, batch_size=4)))


def test_shards_and_batches_have_the_av2_axis(shards: Path) -> None:
    opts = ShardSet.open(shards).options
    assert (opts.dataset, opts.num_history, opts.num_future) == ("argoverse2", H, F)
    batch = _batch(shards)
    assert batch.dataset == "argoverse2" and (batch.num_history, batch.num_future) == (H, F)
    assert batch.x.shape[1:] == (H, 2) and batch.positions.shape[1:] == (H + F, 2) and batch.y.shape[1:] == (F, 2)


@pytest.mark.parametrize("name", [n for n in MODEL_NAMES if n != "cv"])
def test_every_zoo_model_runs_on_av2_batches(shards: Path, name: str) -> None:
    torch.manual_seed(0)
    model = build_model(name, {**small_config(name), "num_history": H, "num_future": F})
    batch = _batch(shards, "train")
    model.train()
    for stage in model.stages[:1]:
        model.configure_stage(stage)
        loss = model.losses(batch, stage)["loss"]
        assert torch.isfinite(loss)
        loss.backward()
    fc = model.predict(batch, k=6, generator=torch.Generator().manual_seed(0))
    assert fc.trajectories.shape == (batch.num_scenes, 6, F, 2) and torch.isfinite(fc.trajectories).all()


def test_train_takes_the_lengths_from_the_shards_and_predicts_60_steps(shards: Path, adm_run: Path) -> None:
    model, data = load_model(adm_run / "stage2.pt")
    assert (data["model_config"]["num_history"], data["model_config"]["num_future"]) == (H, F)
    batch = _batch(shards)
    fc = model.predict(batch, k=6, generator=torch.Generator().manual_seed(0))
    assert fc.trajectories.shape == (batch.num_scenes, 6, F, 2)
    assert torch.allclose(fc.probabilities.sum(-1), torch.ones(batch.num_scenes))


def test_a_model_config_against_the_shards_is_refused(shards: Path, tmp_path: Path) -> None:
    with pytest.raises(AdmbenchError, match="num_history 20"):
        train(shards, tmp_path / "r", model="hivt", model_config={**small_config("hivt"), "num_history": 20},
              config=TRAIN)


def test_an_av1_checkpoint_is_refused_on_av2_shards(shards: Path, tmp_path: Path) -> None:
    model = build_model("hivt", small_config("hivt"))  # AV1's 20 / 30 (the defaults)
    path = save_checkpoint(tmp_path / "av1.pt", {
        "model_name": "hivt", "model_config": model_config_dict(model), "stage": 1,
        "model_state": {k: v.detach().clone() for k, v in model.state_dict().items()}})
    res = admbench_in_process("eval", "--checkpoint", path, "--shards", shards, "--split", "val", "--device", "cpu")
    assert_user_error(res, path, "num_history 20 (shards: 50)", "num_future 30 (shards: 60)")
    # a library caller that skips the check meets the encoder's own refusal, not a shape error
    with pytest.raises(AdmbenchError, match="built for 20 observed steps, the batch has 50"):
        model.predict(_batch(shards))


def test_eval_prints_the_av2_metrics(shards: Path, adm_run: Path, tmp_path: Path) -> None:
    res = admbench_in_process("eval", "--checkpoint", adm_run / "stage2.pt", "--shards", shards, "--split", "val",
                              "--device", "cpu", "--out", tmp_path / "ev")
    assert res.code == 0, res
    assert "Official Argoverse 2 definitions" in res.out and "minADE is the smallest ADE of the K" in res.out
    header = next(line for line in res.out.splitlines() if line.startswith("| K |"))
    assert header == "| K | minADE | minADE@FDE | minFDE | MR | brier-minFDE | brier-minADE |"
    rows = [line.split("|")[1].strip() for line in res.out.splitlines() if line[:4] in ("| 1 ", "| 6 ")]
    assert rows == ["1", "6"]
    import json

    import polars as pl

    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["dataset"] == "argoverse2" and set(summary["metrics"]) == {"K=1", "K=6"}
    per = pl.read_parquet(tmp_path / "ev" / "per_actor.parquet")
    assert per["scenario_id"].n_unique() == per.height == summary["num_scored"]
    m6 = summary["metrics"]["K=6"]
    assert m6["minADE"] <= m6["minADE@FDE"] + 1e-12 and m6["minFDE"] <= summary["metrics"]["K=1"]["minFDE"]


def test_eval_matches_the_av2_definitions(shards: Path) -> None:
    """cv through the whole eval path equals metrics.argoverse2 on the scenes' own futures."""
    from admbench.evaluation.evaluate import evaluate
    from admbench.inference.load import load_model_or_baseline
    from admbench.inference.options import PredictOptions
    from admbench.metrics.argoverse2 import forecasting_metrics

    model, _ = load_model_or_baseline("cv", "cpu", shards=shards)
    assert (model.config.num_history, model.config.num_future) == (H, F)
    scenes = ShardSet.open(shards).load_scenes("val")
    result = evaluate(model, scenes, PredictOptions(device="cpu"))
    pred = result.predictions
    assert pred.trajectories.shape[1:] == (6, F, 2) and pred.dataset == "argoverse2"
    assert pred.scenario_id == [s.scenario_id for s in scenes]
    gt = np.stack([s.city_positions[s.agent_index, H:] for s in scenes])
    want = forecasting_metrics(pred.trajectories, gt, pred.probabilities, k=6)
    got = result.summary["metrics"]["K=6"]
    assert all(abs(got[k] - want[k]) < 1e-9 for k in want)


def test_submit_writes_a_challenge_parquet_that_validates(shards: Path, adm_run: Path, tmp_path: Path) -> None:
    from admbench.submission.argoverse2_parquet import validate_submission_parquet

    out = tmp_path / "sub.parquet"
    res = admbench_in_process("submit", "--checkpoint", adm_run / "stage2.pt", "--shards", shards, "--out", out,
                              "--device", "cpu")
    assert res.code == 0 and "warning" not in res.err, res
    test = ShardSet.open(shards).load_scenes("test")
    expected = {s.scenario_id: {s.track_ids[s.agent_index]} for s in test}
    assert validate_submission_parquet(out, expected) == []
    res = admbench_in_process("submit", "validate", out)
    assert res.code == 0 and "valid Argoverse 2 submission" in res.out, res
    bad = admbench_in_process("submit", "--checkpoint", "cv", "--shards", shards, "--out", tmp_path / "sub.h5")
    assert_user_error(bad, "sub.h5", ".parquet")
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission")
    read = submission.ChallengeSubmission.from_parquet(out)
    assert set(read.predictions) == set(expected)
    for sid, (probs, worlds) in read.predictions.items():  # av2: (probabilities, {track: trajectories})
        (track,) = expected[sid]
        assert worlds[track].shape == (6, F, 2) and np.isclose(probs.sum(), 1.0)


def test_tables_and_render_run_on_av2_shards(shards: Path, adm_run: Path, tmp_path: Path) -> None:
    from admbench.inference.options import PredictOptions
    from admbench.reports import make_table

    cpu = PredictOptions(device="cpu")
    table, _ = make_table("accuracy", out=tmp_path / "t", checkpoints=[("ADM", str(adm_run / "stage2.pt"))],
                          shards=shards, opts=cpu)
    assert [r["method"] for r in table.rows] == ["ADM", "constant velocity"]
    assert all(np.isfinite(r["minFDE"]) and r["minADE"] <= r["minADE@FDE"] for r in table.rows)
    assert "p-minFDE" not in table.columns and table.paper_rows == []
    assert any("Official Argoverse 2 definitions" in n for n in table.notes)
    table, _ = make_table("ablation", out=tmp_path / "t", stage1=str(adm_run / "stage1.pt"), mlp=None,
                          adm=str(adm_run / "stage2.pt"), shards=shards, ks=(6,), ddim_steps=2, opts=cpu)
    assert [r["estimator"] for r in table.rows] == ["none (DDIM from i.i.d. noise)", "ADM"]
    table, _ = make_table("robustness", out=tmp_path / "t", checkpoints=[("CV", "cv")], shards=shards,
                          maps=shards.parent / "root", stds=(0.0, 0.5), opts=cpu)
    clean, noisy = table.rows
    assert clean["minFDE"] != noisy["minFDE"] and "50 observed city positions" in table.notes[0]
    scenario = ShardSet.open(shards).load_scenes("val")[0].scenario_id  # AV2: --scene takes the UUID too
    res = admbench_in_process("render", "--checkpoint", adm_run / "stage2.pt", "--shards", shards, "--scene",
                              scenario, "--out", tmp_path / "s.png", "--device", "cpu")
    assert res.code == 0 and (tmp_path / "s.png").stat().st_size > 1000, res


def test_latency_benches_run_on_av2_shards(shards: Path) -> None:
    """``bench inference`` / ``bench samplers --shards`` build their model for the shards' 50 / 60 steps
    (an AV1-sized model refuses an AV2 batch) and say which scenario they timed."""
    from admbench.bench.inference import run_inference_bench
    from admbench.bench.samplers import run_sampler_bench

    out = run_inference_bench(hidden=16, k=2, repeats=1, warmup=0, slow_repeats=1, samplers=("adm-5", "ddim-2"),
                              shards=shards, split="val", threads=1)
    assert out["scene"]["dataset"] == ARGOVERSE2.name and out["scene"]["scenario_id"]
    assert set(out["results"]) == {"adm-5", "ddim-2"}
    assert all(r["median_ms"] > 0 for r in out["results"].values())
    res = run_sampler_bench(("ddim-2", "adm-5"), hidden=16, k=2, rounds=1, warmup=0, shards=shards, split="val",
                            threads=1)
    assert set(res["results"]) == {"ddim-2", "adm-5"}
