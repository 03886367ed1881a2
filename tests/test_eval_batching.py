"""Batched evaluation (many scenes per forward pass, ``admbench eval``'s default) scores what scene-by-scene
evaluation scores, and ``admbench bench eval`` measures both side by side.

What is equal, and what is not: every deterministic path (HiVT, constant velocity, ADM's sampler with its
injected noise switched off, i.e. the estimator's prior denoised by the same network) gives the same
per-actor metrics at any batch size, to float tolerance: the batch is a disjoint union of scenes (no padding
between them), so batching changes only the order of float reductions. The stochastic samplers draw their
noise from one seeded generator per run, in batch order, so a scene's draws depend on the scenes batched
before it: at a fixed batch size and seed the outputs are bit-identical run to run, across batch sizes
they are other draws of the same distribution (not compared here).
"""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest
import torch

from admbench.evaluation.evaluate import EvalOptions, evaluate
from admbench.models.random_scene import random_scene
from admbench.models.zoo import build_model
from tests.helpers.zoo import small, small_config


@pytest.fixture(scope="module")
def scenes() -> list:
    """Seven scenes of 3 to 11 actors (uneven batches: 3 + 3 + 1 at batch size 3)."""
    rng = np.random.default_rng(4)
    return [random_scene(rng, num_actors=3 + (i * 5) % 9, num_lanes=15 + 3 * i, seq_id=100 + i, extent=40.0)
            for i in range(7)]


def _per_actor(model, scenes, batch_size: int, **kw) -> pl.DataFrame:  # noqa: ANN001
    res = evaluate(model, scenes, EvalOptions(batch_size=batch_size, seed=7, device="cpu", **kw))
    return res.per_actor.sort(["seq_id", "actor"])


def _metric_columns(df: pl.DataFrame) -> list[str]:
    return [c for c in df.columns if c[-2:] in ("K1", "K3", "K6") and not c.startswith("best_index")]


def _deterministic_models() -> list[tuple[str, object, str | None]]:
    torch.manual_seed(0)
    adm = build_model("adm", {**small_config("adm"), "sampler_noise_scale": 0.0})
    return [("hivt", small("hivt"), None), ("cv", build_model("cv"), None), ("adm, noise off", adm, "adm")]


@pytest.mark.parametrize("agents", ["focal", "all"])
def test_batched_equals_scene_by_scene_where_no_noise_is_drawn(scenes, agents: str) -> None:
    for label, model, sampler in _deterministic_models():
        one = _per_actor(model, scenes, 1, sampler=sampler, agents=agents)
        for bs in (3, 32):
            many = _per_actor(model, scenes, bs, sampler=sampler, agents=agents)
            assert many.select(["seq_id", "actor", "track_id", "is_focal"]).equals(
                one.select(["seq_id", "actor", "track_id", "is_focal"])), label
            cols = _metric_columns(one)
            assert cols and "minFDE_K6" in cols
            np.testing.assert_allclose(many.select(cols).to_numpy(), one.select(cols).to_numpy(), rtol=1e-5,
                                       atol=1e-4, err_msg=f"{label} at batch {bs}")
            # the forecasts themselves (best index included), not only their means
            assert many["best_index_K6"].to_list() == one["best_index_K6"].to_list(), label


def test_stochastic_sampler_is_bit_identical_at_a_fixed_batch_size(scenes) -> None:
    torch.manual_seed(0)
    adm = small("adm")  # ADM-5: the estimator's prior + 5 noisy DDPM steps
    a, b = (_per_actor(adm, scenes, 3, sampler="adm") for _ in range(2))
    assert a.equals(b)
    res = evaluate(adm, scenes, EvalOptions(batch_size=3, seed=8, device="cpu", sampler="adm"))
    other = res.per_actor.sort(["seq_id", "actor"])
    cols = _metric_columns(a)
    assert not np.allclose(other.select(cols).to_numpy(), a.select(cols).to_numpy())  # the seed sets the draws


def test_eval_batches_by_default() -> None:
    assert EvalOptions().batch_size == 32


def test_bench_eval_runs_both_modes_side_by_side(tmp_path) -> None:  # noqa: ANN001
    import dataclasses

    from admbench.bench.eval import report_lines, run_eval_bench
    from admbench.shards.write import write_shard_set
    from tests.helpers.train import make_scenes

    write_shard_set(tmp_path, {"val": [dataclasses.replace(s, split="val") for s in make_scenes(5, seed=3)]},
                    shard_size=4)
    r = run_eval_bench(tmp_path, scenes=4, hidden=16, models=("hivt", "cv"), batch_size=4, rounds=2,
                       val_scenes=1000)
    assert r["scenes"] == 4 and len(r["load_avg"]) == 2 and r["machine"]["cores"]
    for spec in ("hivt", "cv"):
        row = r["results"][spec]
        assert row["batched"]["batch_size"] == 4 and row["scene by scene"]["batch_size"] == 1
        assert row["speedup"] > 0 and row["batched"]["scenes_per_s"] > 0
        # deterministic models: both modes score the same
        assert row["batched"]["minFDE"] == pytest.approx(row["scene by scene"]["minFDE"], abs=1e-4)
        assert row["batched"]["val_hours"] == pytest.approx(1000 / row["batched"]["scenes_per_s"] / 3600)
    text = "\n".join(report_lines(r))
    assert "load avg" in text and "scene by scene" in text and "1,000 scenes" in text
