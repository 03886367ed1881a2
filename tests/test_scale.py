"""Paper scale: bf16 autocast keeps the losses of fp32, the paper profile's values and its
smoke run, and ``admbench bench gpu`` on CPU with small settings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from admbench.data.batch import collate
from admbench.models.random_scene import random_scenes
from admbench.training.optim import build_optimizer
from tests.helpers.zoo import small


def _losses(name: str, stage: int, bf16: bool, steps: int = 4) -> list[float]:
    """``steps`` AdamW steps from the same init, data and noise; the loss of each (fp32 or bf16 autocast)."""
    torch.manual_seed(0)
    model = small(name)
    params = list(model.configure_stage(stage))
    model.train()
    opt = build_optimizer(model, params, lr=1e-3, weight_decay=1e-4)
    batch = collate(random_scenes(7, 4, num_actors=8, num_lanes=40))
    torch.manual_seed(1)  # the same diffusion noise in both runs
    out = []
    for _ in range(steps):
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = model.losses(batch, stage)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        out.append(float(loss.detach()))
    return out


@pytest.mark.parametrize("name,stage", [("adm", 1), ("hivt", 1)])
def test_bf16_autocast_losses_within_noise_of_fp32(name: str, stage: int) -> None:
    """bf16 (8-bit mantissa) moves each loss by well under the step-to-step change training makes."""
    fp32, bf16 = _losses(name, stage, False), _losses(name, stage, True)
    assert all(torch.isfinite(torch.tensor(bf16)))
    for a, b in zip(fp32, bf16, strict=True):
        assert b == pytest.approx(a, rel=0.03), (fp32, bf16)
    assert fp32 != bf16  # autocast really ran in bfloat16
    assert bf16[-1] < bf16[0] and fp32[-1] < fp32[0]  # and both trained


def test_paper_profile_is_the_papers_run() -> None:
    from admbench.models.zoo import build_model, default_config
    from admbench.pipeline.profiles import PAPER, PROFILES, paper_train_settings

    assert PROFILES["paper"] is PAPER and PAPER.eval_scenes is None and PAPER.pinned_epochs
    assert set(PAPER.pinned_epochs.values()) == {64} and PAPER.batch_size == 32 and PAPER.lr == 5e-4
    enc = {k: PAPER.hivt_config[k] for k in ("hidden", "num_heads", "num_aa_layers", "num_temporal_layers",
                                             "num_global_layers", "radius")}
    assert enc == {"hidden": 128, "num_heads": 8, "num_aa_layers": 1, "num_temporal_layers": 4,
                   "num_global_layers": 3, "radius": 50.0}
    # the zoo's defaults are the paper's sizes: the profile states them, it does not change them
    for name, cfg in (("adm", PAPER.adm_config), ("hivt", PAPER.hivt_config)):
        assert all(getattr(default_config(name), k) == v for k, v in cfg.items())
    estimator = sum(p.numel() for p in build_model("adm", PAPER.adm_config).estimator.parameters())
    assert 1.5e6 < estimator < 1.7e6  # the paper's 1.6M
    model_cfg, train_cfg = paper_train_settings("hivt")
    assert model_cfg == PAPER.hivt_config and train_cfg == {"epochs": 64, "batch_size": 32, "lr": 5e-4,
                                                            "weight_decay": 1e-4}


def test_smoke_run_shrinks_the_papers_run_and_skips_nothing() -> None:
    """``--max-scenes`` cuts scene counts, training batches and repeated timings; every model, epoch plan,
    sampler, table row, seed and noise level of the paper run stays."""
    import dataclasses

    from admbench.pipeline.profiles import PAPER
    from admbench.pipeline.runner import shrunk_profile

    smoke = shrunk_profile(PAPER, 2)
    changed = {k for k, v in dataclasses.asdict(smoke).items() if v != getattr(PAPER, k)}
    assert changed == {"eval_scenes", "ddpm_scenes", "fast_scenes", "timing_scenes", "timing_warmup",
                       "render_scenes", "batch_size", "smoke"}  # smoke: its report says it is a smoke test
    assert (smoke.eval_scenes, smoke.render_scenes, smoke.batch_size) == (2, 2, 2)
    # the subsets of the tables' scenes stay subsets, as in the full run
    assert (smoke.ddpm_scenes, smoke.fast_scenes, smoke.timing_scenes, smoke.timing_warmup) == (1, 1, 1, 0)
    big = shrunk_profile(PAPER, 64)
    assert (big.batch_size, big.fast_scenes, big.ddpm_scenes, big.timing_scenes) == (32, 24, 32, 32)
    assert shrunk_profile(PAPER, 1).ddpm_scenes == 1


@pytest.mark.slow
def test_paper_profile_smoke_run(tmp_path: Path) -> None:
    """``reproduce --profile paper --max-steps 1 --max-scenes 2``: every step at the paper's model size
    (under 3 minutes on the 2-core CPU, docs/scale.md "Smoke run")."""
    from admbench.datasets.synth import write_synthetic_root
    from admbench.pipeline import run_pipeline
    from admbench.shards.shardset import ShardSet
    from admbench.submission.argoverse1_h5 import validate_submission

    root = tmp_path / "city"
    write_synthetic_root(root, 40, seed=3)
    res = run_pipeline(root, None, tmp_path / "out", work=tmp_path / "work", profile="paper", max_steps=1,
                       max_scenes=2, num_threads=1, workers=1, log=lambda _m: None)
    assert res.plan.eval_scenes == 2 and res.plan.mode == "pinned"
    assert all(tp.epochs == 64 for tp in res.plan.train.values())
    for run in ("adm/stage1.pt", "adm/stage2.pt", "adm-mlp/stage2.pt", "hivt/stage1.pt", "adm-student/stage2.pt"):
        data = torch.load(res.work / "runs" / run, weights_only=True)
        assert data["step"] == 1 and data["model_config"]["hidden"] == 128, run
        assert data["train_config"]["batch_size"] == 2, run
    tables = res.out / "tables"
    assert {p.name for p in tables.glob("*.md")} >= {"inference-time.md", "accuracy.md", "ablation.md",
                                                      "robustness.md", "fast-samplers.md"}
    assert (tables / "robustness.png").is_file() and (tables / "fast-samplers.png").is_file()
    rows = json.loads((res.work / "tables" / "fast-samplers.json").read_text())["rows"]
    assert rows[0]["method"] == "DDPM (reference)" and rows[0]["nfe"] == 1000 and rows[0]["seeds"] == 2
    assert all(r["scenes"] == 1 for r in rows)
    infer = json.loads((res.work / "tables" / "inference-time.json").read_text())["rows"]
    assert [(r["method"], r["steps"], r["scenes"]) for r in infer] == [
        ("DDPM", 1000, 1), ("DDIM", 50, 2), ("DDIM", 30, 2), ("DDIM", 20, 2), ("DDIM", 5, 2), ("ADM", 5, 2),
        ("HiVT", None, 2)]
    assert all(r["timed_scenes"] == 1 for r in infer)
    h5 = res.work / "submission" / "test.h5"
    assert validate_submission(h5, ShardSet.open(res.work / "shards").seq_ids("test"), num_modes=6) == []
    assert res.report.is_file()


@pytest.mark.slow
def test_bench_gpu_on_cpu_small(tmp_path: Path) -> None:
    from admbench.bench.gpu import markdown, run_gpu_bench

    r = run_gpu_bench("cpu", None, scenes=40, hidden=16, samplers=("adm-5", "ddim-5"), repeats=2, slow_repeats=1,
                      warmup=1, train_steps=1, train_batch=4, eval_scenes=8, eval_batch=8, single_scenes=4, workers=1)
    assert r["info"]["device"] == "cpu" and r["info"]["torch"] == torch.__version__
    assert set(r["latency"]["rows"]) == {"adm-5", "ddim-5", "hivt"}
    assert r["latency"]["rows"]["adm-5"]["paper_ms"] == 136.7
    assert all(row["median_ms"] > 0 for row in r["latency"]["rows"].values())
    assert set(r["training"]) == {"fp32", "bf16"} and all(t["scenes_per_s"] > 0 for t in r["training"].values())
    ev = r["evaluation"]
    assert ev["adm-5 batched"]["scenes"] == 8 and ev["adm-5 scene by scene"]["scenes"] == 4
    assert ev["adm-5 batched"]["peak_mem_mb"] > 0
    text = markdown(r)
    assert "| adm-5 |" in text and "| bf16 |" in text and "scene by scene" in text
    json.dumps(r)  # what --out writes


def test_tables_stream_a_large_split(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Past IN_MEMORY_SCENES the tables read the scenes from the shards on every pass (never all at once)."""
    import dataclasses

    import admbench.reports.scenes as rs
    from admbench.shards.write import write_shard_set
    from tests.helpers.train import make_scenes

    scenes = [dataclasses.replace(s, split="val") for s in make_scenes(7, seed=2)]
    write_shard_set(tmp_path, {"val": scenes}, shard_size=4)  # two shards
    ids = [s.seq_id for s in rs.load_eval_scenes(tmp_path, "val", None)]
    monkeypatch.setattr(rs, "IN_MEMORY_SCENES", 3)
    streamed = rs.load_eval_scenes(tmp_path, "val", 6)
    assert isinstance(streamed, rs.StreamedScenes) and len(streamed) == 6
    assert [s.seq_id for s in streamed] == ids[:6] == [s.seq_id for s in streamed]  # twice: a new pass
    assert isinstance(streamed[:5], rs.StreamedScenes) and isinstance(streamed[:2], list)
    assert [s.seq_id for s in streamed[:2]] == ids[:2] and streamed[-1].seq_id == ids[5]
    with pytest.raises(IndexError):
        streamed[6]
