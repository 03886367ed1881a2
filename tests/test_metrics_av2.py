"""Argoverse 2 metrics: hand-worked cases, and agreement with av2's own functions combined per track as
the challenge script does (skipped when ``av2`` is not installed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from admbench.errors import AdmbenchError
from admbench.metrics.argoverse2 import (
    LEADERBOARD_COLUMNS,
    challenge_round,
    forecasting_metrics,
    leaderboard_metrics,
    per_scenario_metrics,
)


def _scene():
    gt = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]])
    f0 = [[0, 1], [1, 1], [2, 1]]  # ADE 1, FDE 1
    f1 = [[0, 3], [1, 0], [2, 0]]  # ADE 1, FDE 0
    f2 = [[0, 0], [1, 0], [2, 2.5]]  # ADE 2.5/3, FDE 2.5
    return np.array([[f0, f1, f2]], dtype=np.float64), gt


def test_two_minade_readings() -> None:
    f, gt = _scene()
    m = forecasting_metrics(f, gt, k=6)
    assert m == pytest.approx({"minADE": 2.5 / 3, "minADE@FDE": 1.0, "minFDE": 0.0, "MR": 0.0})
    assert per_scenario_metrics(f, gt)["best_index"].tolist() == [1]


def test_k1_is_the_most_probable_and_brier_normalises_over_all_modes() -> None:
    f, gt = _scene()
    p = np.array([[0.1, 0.2, 0.3]])  # sums to 0.6: normalised to 1/6, 1/3, 1/2
    k1 = forecasting_metrics(f, gt, p, k=1)
    assert k1["minFDE"] == pytest.approx(2.5) and k1["MR"] == 1.0 and k1["minADE"] == pytest.approx(2.5 / 3)
    assert k1["brier-minFDE"] == pytest.approx(2.5 + 0.5**2)
    k2 = forecasting_metrics(f, gt, p, k=2)  # f2 and f1 compete; p of f1 normalised over all three
    assert k2["minFDE"] == 0.0 and k2["brier-minFDE"] == pytest.approx((1 - 1 / 3) ** 2)
    assert k2["minADE"] == pytest.approx(2.5 / 3) and k2["brier-minADE"] == pytest.approx(2.5 / 3 + 0.25)
    assert forecasting_metrics(f, gt, p, k=20) == forecasting_metrics(f, gt, p, k=3)  # K > M keeps all


def test_ties_strict_threshold_zero_sum_and_bad_probabilities() -> None:
    gt = np.zeros((1, 2, 2))
    f = np.zeros((1, 3, 2, 2))
    f[0, :, -1, 0] = 2.0  # every FDE exactly 2.0: not a miss (strict >)
    assert forecasting_metrics(f, gt)["MR"] == 0.0
    p = np.array([[0.3, 0.3, 0.4]])
    per = per_scenario_metrics(f, gt, p, k=2)  # order 2, 0, 1 (stable); all tie: the first, index 2
    assert per["best_index"].tolist() == [2] and per["best_probability"] == pytest.approx([0.4])
    with np.errstate(all="ignore"):
        zero = per_scenario_metrics(f, gt, np.zeros((1, 3)))
    assert math.isnan(zero["brier-minFDE"][0]) and zero["minFDE"][0] == 2.0  # av2 gives NaN too
    for bad in (np.array([[0.5, 0.7, -0.2]]), np.array([[1.5, 0, 0]]), np.array([[np.nan, 0.5, 0.5]])):
        with pytest.raises(AdmbenchError):
            forecasting_metrics(f, gt, bad)
    with pytest.raises(AdmbenchError, match="ground truth"):
        forecasting_metrics(f, np.zeros((1, 3, 2)))
    with pytest.raises(AdmbenchError, match="no scenarios"):
        forecasting_metrics(np.zeros((0, 6, 60, 2)), np.zeros((0, 60, 2)))


def test_leaderboard_columns_and_rounding() -> None:
    f, gt = _scene()
    cols = leaderboard_metrics(f, gt, np.array([[0.2, 0.3, 0.5]]))
    assert list(cols) == [c for c, _, _ in LEADERBOARD_COLUMNS] + ["minADE@FDE (K=6)"]
    assert "brier-minFDE (K=6)" not in leaderboard_metrics(f, gt)
    assert challenge_round(0.123456) == 0.1235 and challenge_round(2.0) == 2.0


def _random_inputs(seed: int, s: int, m: int, h: int = 60):
    """Random forecasts with forced degeneracies: identical modes, equal FDEs with different paths,
    equal and zero probabilities."""
    rng = np.random.default_rng(seed)
    gt = np.cumsum(rng.normal(size=(s, h, 2)), axis=1) * 10.0
    f = gt[:, None] + rng.normal(scale=rng.uniform(0.1, 5.0, size=(s, m, 1, 1)), size=(s, m, h, 2))
    p = rng.dirichlet(np.ones(m), size=s)
    if m >= 3:
        f[::3, 1] = f[::3, 0]  # identical modes
        f[1::3, 2, -1] = f[1::3, 0, -1]  # same endpoint, different path: FDE tie, ADE differs
        p[::4, 1] = p[::4, 0]  # equal probabilities
        p[2::5, 2] = 0.0  # a zero probability
        f[3::7, :, -1] = gt[3::7, None, -1] + np.array([2.0, 0.0])  # FDE exactly at the threshold
    p[5::11] = 1.0 / m  # uniform
    return f, gt, p


def _av2_reference(f, gt, p, k):
    """av2's functions combined per track as the challenge's compute_track_results does, with the rows
    first sorted by descending probability (stable here: see the module docstring on ties)."""
    metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")
    out = {n: [] for n in ("minADE", "minADE@FDE", "minFDE", "MR", "brier-minFDE", "brier-minADE")}
    for s in range(len(gt)):
        idx = sorted(range(f.shape[1]), key=lambda i: -p[s][i])
        traj, probs = f[s][idx], p[s][idx]
        fde = metrics.compute_fde(traj, gt[s])
        ade = metrics.compute_ade(traj, gt[s])
        missed = metrics.compute_is_missed_prediction(traj, gt[s])
        with np.errstate(all="ignore"):
            bfde = metrics.compute_brier_fde(traj, gt[s], probs, normalize=True)
            bade = metrics.compute_brier_ade(traj, gt[s], probs, normalize=True)
        i_fde, i_ade = int(np.argmin(fde[:k])), int(np.argmin(ade[:k]))
        for name, value in (("minADE", ade[i_ade]), ("minADE@FDE", ade[i_fde]), ("minFDE", fde[i_fde]),
                            ("MR", float(missed[i_fde])), ("brier-minFDE", bfde[i_fde]),
                            ("brier-minADE", bade[i_ade])):
            out[name].append(float(value))
    return {n: np.array(v) for n, v in out.items()}


@pytest.mark.parametrize("seed,s,m,k", [(0, 200, 6, 6), (1, 200, 6, 1), (2, 100, 3, 6), (3, 100, 8, 6),
                                        (4, 50, 1, 6), (5, 100, 8, 1)])
def test_equal_to_av2_per_scenario(seed: int, s: int, m: int, k: int) -> None:
    f, gt, p = _random_inputs(seed, s, m)
    ref = _av2_reference(f, gt, p, k)
    ours = per_scenario_metrics(f, gt, p, k=k)
    for name, values in ref.items():
        np.testing.assert_allclose(ours[name], values, rtol=0, atol=1e-9, err_msg=name)


def test_equal_to_av2_with_zero_probability_sums() -> None:
    f, gt, p = _random_inputs(7, 20, 6)
    p[::2] = 0.0
    ref = _av2_reference(f, gt, p, 6)
    with np.errstate(all="ignore"):
        ours = per_scenario_metrics(f, gt, p, k=6)
    for name, values in ref.items():
        np.testing.assert_allclose(ours[name], values, rtol=0, atol=1e-9, equal_nan=True, err_msg=name)
    assert np.isnan(ours["brier-minFDE"][::2]).all()
