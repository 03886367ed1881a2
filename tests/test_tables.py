"""End to end on disk: shards of random scenes, a tiny ADM trained for two steps per stage through the
training library, then ``admbench eval``, ``submit`` (+ validate, score) and every ``table``."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import h5py
import pytest
from click.testing import CliRunner

from admbench.cli import cli
from admbench.models.random_scene import random_scenes

TINY = dict(hidden=16, num_heads=2, num_temporal_layers=1, num_global_layers=1, denoiser_layers=1, denoiser_heads=2,
            estimator_enc_width=16, estimator_dec_width=16, mlp_estimator_width=16, diffusion_steps=20)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from admbench.models.checkpoint import model_config_dict, save_checkpoint
    from admbench.models.zoo import build_model
    from admbench.shards.write import write_shard_set
    from admbench.training.loop import train

    root = tmp_path_factory.mktemp("tables")
    shards = root / "shards"
    parts = {"train": random_scenes(1, 16, num_actors=6, num_lanes=20),
             "val": random_scenes(2, 8, num_actors=6, num_lanes=20),
             "test": random_scenes(3, 5, num_actors=6, num_lanes=20, with_future=False)}
    for split, scenes in parts.items():
        for i, s in enumerate(scenes):
            s.split, s.seq_id = split, {"train": 0, "val": 1000, "test": 5000}[split] + i
    write_shard_set(shards, parts, radius=50.0)
    tc = dict(epochs=1, max_steps=1, batch_size=8, val_split=None, device="cpu", progress=False)
    train(shards, root / "run", stage=1, model="adm", model_config=TINY, config=tc)
    train(shards, root / "run", stage=2, init_from=root / "run" / "stage1.pt", config=tc)
    mlp = build_model("adm-mlp", TINY)  # untrained: the ablation table only needs a loadable stage-2 checkpoint
    save_checkpoint(root / "mlp.pt", {"model_name": "adm-mlp", "model_config": model_config_dict(mlp),
                                      "model_state": mlp.state_dict(), "stage": 2})
    return {"root": root, "shards": shards, "stage1": root / "run" / "stage1.pt", "stage2": root / "run" / "stage2.pt",
            "mlp": root / "mlp.pt"}


def invoke(*args: object) -> str:
    res = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return res.output


def test_eval_command(run) -> None:
    out = run["root"] / "eval"
    text = invoke("eval", "--checkpoint", run["stage2"], "--shards", run["shards"], "--split", "val", "--out", out,
                  "--device", "cpu", "--agents", "all")
    assert "| 6 |" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["num_scenes"] == 8 and summary["split"] == "val" and summary["device"] == "cpu"
    assert set(summary["metrics"]) == {"K=1", "K=3", "K=6"} and "metrics_focal" in summary
    assert summary["command"].startswith("admbench ")
    for written in ("summary.json", "summary.md"):  # paths relative to the working directory, as the tables'
        absolute = re.compile(r'(^|[\s`"=])' + re.escape(str(run["root"])))  # relative forms hold it as a tail
        assert not absolute.search((out / written).read_text()), written
    import polars as pl

    assert pl.read_parquet(out / "per_actor.parquet").height == summary["num_scored"]
    text = invoke("eval", "--checkpoint", "cv", "--shards", run["shards"], "--device", "cpu", "--max-scenes", "3")
    assert "3 scenes" in text


def test_submit_validate_score(run) -> None:
    h5 = run["root"] / "sub" / "test.h5"
    text = invoke("submit", "--checkpoint", run["stage2"], "--shards", run["shards"], "--split", "test", "--out", h5,
                  "--device", "cpu")
    assert "test server is gone" in text
    with h5py.File(h5) as f:
        rows = f["argoverse_forecasting"][()]
    assert rows.shape == (5 * 6 * 30, 4) and sorted(set(rows[:, 0].astype(int))) == list(range(5000, 5005))
    assert "valid (all 5 sequences" in invoke("submit", "validate", h5, "--shards", run["shards"], "--split", "test")
    res = CliRunner().invoke(cli, ["submit", "validate", str(h5), "--shards", str(run["shards"]), "--split", "val"])
    assert res.exit_code == 1 and "missing" in res.output and "unexpected" in res.output
    val_h5 = run["root"] / "sub" / "val.h5"
    invoke("submit", "--checkpoint", run["stage2"], "--shards", run["shards"], "--split", "val", "--out", val_h5,
           "--device", "cpu")
    table = invoke("submit", "score", val_h5, "--shards", run["shards"], "--split", "val")
    assert "brier-minFDE" in table and "| 6 |" in table
    # the file scores as evaluate() does on the same predictions (same seed, same scenes)
    from admbench.evaluation.evaluate import EvalOptions, evaluate_checkpoint
    from admbench.submission.argoverse1_h5 import score_submission

    got = score_submission(val_h5, run["shards"], "val")
    want = evaluate_checkpoint(run["stage2"], run["shards"], "val", EvalOptions(device="cpu")).summary["metrics"]
    for k in (1, 3, 6):
        for name in ("minADE", "minFDE", "MR", "brier-minFDE"):
            assert got[k][name] == pytest.approx(want[f"K={k}"][name], abs=1e-4)


def _table_files(out: Path, name: str) -> tuple[str, list[dict[str, str]], dict]:
    md = (out / f"{name}.md").read_text()
    rows = list(csv.DictReader((out / f"{name}.csv").open()))
    meta = json.loads((out / f"{name}.json").read_text())
    assert "## How this was made" in md and "command: `admbench table" in md and "device: cpu" in md
    assert meta["meta"]["command"].startswith("admbench table") and meta["meta"]["device"] == "cpu"
    return md, rows, meta


def test_recorded_paths_are_relative_to_the_working_directory() -> None:
    from admbench.core.paths import shown_command, shown_path

    assert shown_path("/w/main/work/x", cwd="/w/main") == "work/x"
    assert shown_path("/tmp/a.py", cwd="/w/main") == "../../tmp/a.py"
    assert shown_command("admbench t --root /w/main/d --out=/w/main/r ADM=/w/x  -n 3 (note)", cwd="/w/main") == \
        "admbench t --root d --out=r ADM=../x  -n 3 (note)"


def test_inference_time_table(run) -> None:
    out = run["root"] / "tables"
    invoke("table", "inference-time", "--stage1", run["stage1"], "--stage2", run["stage2"], "--shards", run["shards"],
           "--out", out, "--device", "cpu", "--ddpm-max-scenes", "2", "--timing-scenes", "2", "--warmup", "1",
           "--ddim-steps", "5,3", "--max-scenes", "4", "--paper")
    md, rows, _ = _table_files(out, "inference-time")
    ours = [r for r in rows if r["source"] == "admbench (measured)"]
    assert [(r["method"], r["steps"]) for r in ours] == [("DDPM", "20"), ("DDIM", "5"), ("DDIM", "3"), ("ADM", "5")]
    assert ours[0]["scenes"] == "2" and ours[1]["scenes"] == "4" and "first 2 scenes only" in md
    assert all(float(r["ms"]) > 0 and float(r["ms_p90"]) >= float(r["ms"]) for r in ours)
    paper = [r for r in rows if r["source"].startswith("paper:")]
    assert len(paper) == 7 and "Paper (published numbers, not measured here)" in md and "11578.9" in md


def test_accuracy_table(run, monkeypatch: pytest.MonkeyPatch) -> None:
    out = run["root"] / "tables"
    monkeypatch.chdir(run["root"])  # absolute paths given, recorded relative to the working directory
    invoke("table", "accuracy", "--checkpoint", f"ADM={run['stage2']}", "--shards", run["shards"], "--out", out,
           "--device", "cpu")
    md, rows, _ = _table_files(out, "accuracy")
    assert str(run["root"]) not in md and "val split of `shards`" in md and "--shards shards" in md
    assert [r["method"] for r in rows] == ["ADM", "constant velocity"]  # no --paper: no paper rows
    assert float(rows[0]["brier-minFDE"]) > 0 and "Paper" not in md


def test_ablation_table(run) -> None:
    out = run["root"] / "tables"
    invoke("table", "ablation", "--stage1", run["stage1"], "--mlp", run["mlp"], "--adm", run["stage2"], "--ks", "6,20",
           "--ddim-steps", "5", "--shards", run["shards"], "--out", out, "--device", "cpu", "--paper")
    _, rows, _ = _table_files(out, "ablation")
    ours = [r for r in rows if r["source"] == "admbench (measured)"]
    assert [(r["estimator"], r["K"]) for r in ours] == [("none (DDIM from i.i.d. noise)", "6"),
                                                         ("none (DDIM from i.i.d. noise)", "20"), ("MLP", "6"),
                                                         ("ADM", "6")]
    from admbench.models.checkpoint import load_model

    model, _ = load_model(run["stage2"])
    assert int(ours[3]["params"].replace(",", "")) == sum(p.numel() for p in model.estimator.parameters())
    assert int(ours[2]["params"].replace(",", "")) > 0 and ours[0]["params"] == ""


def test_robustness_table(run, monkeypatch: pytest.MonkeyPatch) -> None:
    from admbench.inference.options import PredictOptions
    from admbench.reports import make_table, robustness
    from tests.helpers.maps import NoLanes

    monkeypatch.setattr(robustness, "load_maps", lambda maps, dataset, centerline="json": NoLanes())
    out = run["root"] / "tables"
    table, paths = make_table("robustness", out=out, paper=True, checkpoints=[("ADM", run["stage2"]), ("CV", "cv")],
                              shards=run["shards"], maps=run["root"], stds=(0.0, 0.5, 1.0),
                              opts=PredictOptions(device="cpu"))
    assert [(r["method"], r["noise_std"]) for r in table.rows] == [(m, s) for m in ("ADM", "CV") for s in (0, 0.5, 1)]
    cv = [r["minFDE"] for r in table.rows if r["method"] == "CV"]
    assert cv[2] > cv[0]  # noisy history hurts constant velocity
    png = paths["png"].read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    assert "no published numbers" in paths["markdown"].read_text()
    res = CliRunner().invoke(cli, ["table", "robustness", "--checkpoint", "cv", "--shards", str(run["shards"]),
                                   "--out", str(out)])
    assert res.exit_code == 2 and "--maps" in res.output, res.output


def test_bad_inputs_are_one_line_errors(run, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from admbench.cli import main

    def fails(*args: object) -> str:
        with pytest.raises(SystemExit) as exc:
            main([str(a) for a in args])
        err = capsys.readouterr().err
        assert exc.value.code == 2, err
        assert err.startswith("admbench: error:") and err.count("\n") == 1, err
        return err

    assert "checkpoint not found" in fails("eval", "--checkpoint", tmp_path / "x.pt", "--shards", run["shards"])
    assert "nope" in fails("eval", "--checkpoint", "cv", "--shards", run["shards"], "--split", "nope")
    assert "NAME=PATH" in fails("table", "accuracy", "--checkpoint", "=x", "--shards", run["shards"], "--out", tmp_path)
    assert "needs --checkpoint" in fails("submit")
    assert "no such file" in fails("submit", "score", tmp_path / "none.h5", "--shards", run["shards"])


@pytest.mark.realdata
def test_robustness_command_with_real_maps(run, real_maps: Path) -> None:
    out = run["root"] / "tables-real"
    invoke("table", "robustness", "--checkpoint", "CV=cv", "--maps", real_maps, "--stds", "0,1", "--shards",
           run["shards"], "--out", out, "--device", "cpu", "--max-scenes", "4")
    _, rows, _ = _table_files(out, "robustness")
    assert [r["noise_std"] for r in rows] == ["0.0", "1.0"] and (out / "robustness.png").is_file()


def test_committed_reports_hold_no_absolute_path() -> None:
    import re

    reports = Path(__file__).resolve().parent.parent / "reports"
    absolute = re.compile(r"(?:^|[\s`'\"(=,])(/(?:[\w.@+-]+/)+[\w.@+-]*)")
    found = [f"{p.relative_to(reports)}: {m.group(1)}" for p in sorted(reports.rglob("*"))
             if p.suffix in (".md", ".csv", ".json") for m in absolute.finditer(p.read_text())]
    assert found == []
