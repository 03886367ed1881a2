"""Ranking, diversity and smoothness beside the official metrics, and the smoke-test mark of tables."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from admbench.evaluation.forecast_stats import diversity, forecast_stats, smoothness
from admbench.evaluation.outputs import summary_markdown
from admbench.reports.common import SMOKE_TEST, Table, write_table


def test_diversity_is_the_mean_pairwise_distance_of_the_final_points() -> None:
    t = np.zeros((2, 3, 30, 2))
    t[0, 1, -1] = [3.0, 4.0]  # actor 0: ends at (0,0), (3,4), (0,0): pairs 5, 0, 5
    t[1, :, -1] = [[0, 0], [0, 2], [0, 4]]  # actor 1: pairs 2, 4, 2
    assert math.isclose(diversity(t), (10 / 3 + 8 / 3) / 2)
    assert diversity(t[:, :1]) == 0.0
    assert diversity(np.repeat(t[:, :1], 6, axis=1)) == 0.0  # six copies (constant velocity) do not spread


def test_smoothness_scores_acceleration_and_zigzag() -> None:
    steps = np.arange(30, dtype=np.float64)
    line = np.stack([2.0 * steps, np.zeros(30)], -1)
    assert smoothness(line[None, None]) == 0.0
    accel = np.stack([0.5 * 0.3 * steps ** 2, np.zeros(30)], -1)
    assert math.isclose(smoothness(accel[None, None]), 0.3)
    zig = line.copy()
    zig[:, 1] = 0.5 * (-1.0) ** steps  # amplitude 0.5 about the line: second difference 4 * 0.5
    assert math.isclose(smoothness(zig[None, None]), 2.0)


def test_forecast_stats_of_predictions() -> None:
    from admbench.inference.predict import Predictions

    steps = np.arange(30, dtype=np.float64)
    gt = np.stack([steps, 0.1 * steps ** 2 / 2], -1)[None].repeat(2, 0)
    traj = np.zeros((2, 6, 30, 2))
    traj[..., 0] = steps
    traj[:, :, -1, 1] = np.arange(6)
    pred = Predictions(seq_id=np.array([1, 2]), city=["PIT", "MIA"], track_id=["a", "b"], actor=np.array([0, 0]),
                       is_focal=np.array([True, True]), trajectories=traj, probabilities=None, ground_truth=gt,
                       has_ground_truth=np.array([True, False]))
    s = forecast_stats(pred)
    assert math.isclose(s["smooth_gt_m"], 0.1)
    i, j = np.triu_indices(6, 1)
    assert math.isclose(s["diversity_m"], float(np.abs(i - j).mean()))
    assert s["smooth_m"] > 0
    summary = {"metrics": {"K=1": {"minFDE": 2.0}, "K=6": {"minFDE": 1.0}}, "num_scenes": 2, "num_scored": 1,
               "forecasts": s}
    assert "diversity 2.3333 m" in summary_markdown(summary) and "ground truth 0.1000 m" in summary_markdown(summary)


def test_smoke_test_tables_say_so_on_their_first_line(tmp_path: Path) -> None:
    table = Table("accuracy", "Accuracy on val (K=6)", ["method", "minFDE"], [{"method": "cv", "minFDE": 7.0}])
    paths = write_table(table, tmp_path / "quick", smoke_test=True)
    first = paths["markdown"].read_text().splitlines()[0]
    assert first == SMOKE_TEST and "not results" in first
    assert json.loads(paths["json"].read_text())["meta"]["smoke_test"] is True
    paths = write_table(table, tmp_path / "full")
    assert paths["markdown"].read_text().startswith("# Accuracy on val")


@pytest.mark.usefixtures("one_torch_thread")
def test_run_metrics_gives_k1_beside_k6_and_the_forecast_columns() -> None:
    from admbench.models.zoo import build_model
    from admbench.reports.scenes import run_metrics
    from tests.helpers.train import make_scenes

    scenes = make_scenes(3, seed=4)
    met = run_metrics(build_model("cv"), scenes, k=6, device="cpu")
    assert met["diversity_m"] == 0.0  # six identical copies
    assert math.isclose(met["minFDE@1"], met["minFDE"])  # ... so the first is as good as the best
    assert met["smooth_gt_m"] is not None and met["smooth_m"] >= 0.0
    assert set(met) >= {"minADE", "minFDE", "MR", "minFDE@1", "diversity_m", "smooth_m", "smooth_gt_m"}
