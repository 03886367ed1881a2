"""The metrics against hand-worked values and against a plain per-scene loop that mirrors the
official argoverse-api evaluation (written here independently, one scene and one trajectory at a time)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from admbench.errors import AdmbenchError
from admbench.metrics.argoverse1 import (
    drivable_area_compliance,
    forecasting_metrics,
    leaderboard_metrics,
    per_scene_dac,
    per_scene_metrics,
)

LN20 = -math.log(0.05)


def reference_metrics(forecasts, gt, probs, k, horizon, thr):
    """Straightforward loop over scenes with the official semantics (see argoverse1.md section 5)."""
    ade_l, fde_l, miss_l, pade, pfde, pmr, bade, bfde = ([] for _ in range(8))
    for s in range(len(gt)):
        traj = list(forecasts[s])
        n = min(k, len(traj))
        if probs is not None:
            ps = list(probs[s])
            idx = sorted(range(len(ps)), key=lambda i: -ps[i])  # Python's sort is stable
            kept_p = [ps[i] for i in idx[:n]]
            total = sum(kept_p)
            kept_p = [p / total for p in kept_p]
        else:
            idx = list(range(len(traj)))
        kept = [traj[i] for i in idx[:n]]
        best, best_fde = 0, float("inf")
        for j, t in enumerate(kept):
            d = t[:horizon][-1] - gt[s][:horizon][-1]
            fde = math.sqrt(d[0] ** 2 + d[1] ** 2)
            if fde < best_fde:
                best, best_fde = j, fde
        t = kept[best][:horizon]
        g = gt[s][:horizon]
        ade = sum(math.sqrt((t[i, 0] - g[i, 0]) ** 2 + (t[i, 1] - g[i, 1]) ** 2) for i in range(len(t))) / len(t)
        ade_l.append(ade)
        fde_l.append(best_fde)
        miss_l.append(best_fde > thr)
        if probs is not None:
            p = kept_p[best]
            pen = min(-math.log(p) if p > 0 else math.inf, LN20)
            pade.append(pen + ade)
            pfde.append(pen + best_fde)
            pmr.append(1.0 if best_fde > thr else 1.0 - p)
            bade.append((1 - p) ** 2 + ade)
            bfde.append((1 - p) ** 2 + best_fde)
    out = {"minADE": sum(ade_l) / len(ade_l), "minFDE": sum(fde_l) / len(fde_l), "MR": sum(miss_l) / len(miss_l)}
    if probs is not None:
        out.update({"p-minADE": sum(pade) / len(pade), "p-minFDE": sum(pfde) / len(pfde),
                    "p-MR": sum(pmr) / len(pmr), "brier-minADE": sum(bade) / len(bade),
                    "brier-minFDE": sum(bfde) / len(bfde)})
    return out


def _scene():
    gt = np.array([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]])
    f0 = [[0, 1], [1, 1], [2, 1]]  # ADE 1, FDE 1
    f1 = [[0, 0], [1, 0], [2, 1]]  # ADE 1/3, FDE 1 (ties with f0)
    f2 = [[0, 0], [1, 0], [5, 0]]  # ADE 1, FDE 3
    return np.array([[f0, f1, f2]], dtype=np.float64), gt


def test_fde_tie_goes_to_first_and_minade_is_of_min_fde_trajectory() -> None:
    f, gt = _scene()
    m = forecasting_metrics(f, gt, k=6, horizon=3)
    assert m == pytest.approx({"minADE": 1.0, "minFDE": 1.0, "MR": 0.0})  # f0 wins the tie, not f1's ADE 1/3
    assert set(m) == {"minADE", "minFDE", "MR"}
    assert per_scene_metrics(f, gt, horizon=3)["best_index"].tolist() == [0]


def test_probability_order_renormalisation_and_k() -> None:
    f, gt = _scene()
    probs = np.array([[0.2, 0.5, 0.3]])
    m = forecasting_metrics(f, gt, probs, k=6, horizon=3)  # sorted f1, f2, f0: f1 is first of the tie
    assert m["minADE"] == pytest.approx(1 / 3) and m["minFDE"] == pytest.approx(1.0)
    assert m["p-minADE"] == pytest.approx(math.log(2) + 1 / 3)
    assert m["p-minFDE"] == pytest.approx(math.log(2) + 1)
    assert m["p-MR"] == pytest.approx(0.5)
    assert m["brier-minADE"] == pytest.approx(0.25 + 1 / 3)
    assert m["brier-minFDE"] == pytest.approx(1.25)
    m2 = forecasting_metrics(f, gt, probs, k=2, horizon=3)  # keeps f1 (0.5), f2 (0.3) -> 0.625, 0.375
    assert m2["brier-minFDE"] == pytest.approx(0.375**2 + 1)
    assert m2["p-MR"] == pytest.approx(0.375)
    m1 = forecasting_metrics(f, gt, probs, k=1, horizon=3)  # f1 alone, renormalised to 1
    assert m1["p-minFDE"] == pytest.approx(1.0) and m1["brier-minFDE"] == pytest.approx(1.0)
    assert m1["p-MR"] == pytest.approx(0.0)
    # without probabilities k=1 takes the first given trajectory
    assert forecasting_metrics(f[:, ::-1], gt, k=1, horizon=3)["minFDE"] == pytest.approx(3.0)


def test_k_larger_than_m_and_unnormalised_probabilities() -> None:
    f, gt = _scene()
    probs = np.array([[0.1, 0.1, 0.2]])  # renormalised to 0.25, 0.25, 0.5
    m = forecasting_metrics(f, gt, probs, k=40, horizon=3)
    # order f2 (0.5), f0, f1 (stable among the 0.1s): tie f0/f1 -> f0, p = 0.25
    assert m["minADE"] == pytest.approx(1.0)
    assert m["brier-minFDE"] == pytest.approx(0.75**2 + 1)
    assert m["p-minFDE"] == pytest.approx(-math.log(0.25) + 1)


def test_stable_sort_of_equal_probabilities() -> None:
    f, gt = _scene()
    probs = np.array([[0.3, 0.3, 0.3]])  # equal: order stays f0, f1, f2; k=1 keeps f0
    assert forecasting_metrics(f, gt, probs, k=1, horizon=3)["minADE"] == pytest.approx(1.0)
    probs = np.array([[0.3, 0.4, 0.3]])
    assert forecasting_metrics(f, gt, probs, k=1, horizon=3)["minADE"] == pytest.approx(1 / 3)


def test_strict_miss_threshold() -> None:
    gt = np.zeros((2, 30, 2))
    f = np.zeros((2, 1, 30, 2))
    f[0, 0, -1] = [0.0, 2.0]  # FDE exactly 2.0: not a miss
    f[1, 0, -1] = [0.0, np.nextafter(2.0, 3.0)]  # just above: a miss
    per = per_scene_metrics(f, gt, np.ones((2, 1)))
    assert per["MR"].tolist() == [0.0, 1.0]
    assert per["p-MR"].tolist() == [0.0, 1.0]  # p = 1 after renormalisation: 1 - p = 0
    assert forecasting_metrics(f, gt, miss_threshold=1.0)["MR"] == 1.0


def test_low_probability_floor() -> None:
    gt = np.zeros((1, 30, 2))
    f = np.stack([np.zeros((30, 2)), np.full((30, 2), 9.0)])[None]  # the right one has tiny probability
    for p_best in (0.01, 0.0):
        m = forecasting_metrics(f, gt, np.array([[p_best, 1 - p_best]]))
        assert m["p-minFDE"] == pytest.approx(LN20)  # -ln 0.01 = 4.6 and -ln 0 = inf are capped at -ln 0.05
        assert m["p-MR"] == pytest.approx(1 - p_best)
    m = forecasting_metrics(f, gt, np.array([[0.5, 0.5]]))
    assert m["p-minADE"] == pytest.approx(math.log(2))


def test_horizon_slices_both() -> None:
    gt = np.zeros((1, 30, 2))
    f = np.zeros((1, 1, 30, 2))
    f[0, 0, 10:] = 3.0
    assert forecasting_metrics(f, gt, horizon=10)["minFDE"] == 0.0
    assert forecasting_metrics(f, gt, horizon=11)["minFDE"] == pytest.approx(3 * math.sqrt(2))


@pytest.mark.parametrize("k", [1, 3, 6, 9])
@pytest.mark.parametrize("with_probs", [False, True])
def test_agrees_with_reference_loop(k: int, with_probs: bool) -> None:
    rng = np.random.default_rng(k)
    s, m = 200, 6
    gt = rng.normal(size=(s, 30, 2)).cumsum(1)
    f = gt[:, None] + rng.normal(scale=2.0, size=(s, m, 30, 2))
    f[::7, 3] = f[::7, 1]  # exact FDE ties
    probs = rng.dirichlet(np.ones(m), size=s) if with_probs else None
    if probs is not None:
        probs[::5, 2] = probs[::5, 4]  # equal probabilities: stable order matters
        probs[::11, 0] = 1e-4  # below the floor
    got = forecasting_metrics(f, gt, probs, k=k, horizon=30, miss_threshold=2.0)
    ref = reference_metrics(f, gt, probs, k, 30, 2.0)
    assert set(got) == set(ref)
    for key in ref:
        assert abs(got[key] - ref[key]) < 1e-9, key
    lb = leaderboard_metrics(f, gt, probs, ks=(1, 3, 6))
    assert lb[6] == forecasting_metrics(f, gt, probs, k=6)


def test_bad_shapes_raise() -> None:
    with pytest.raises(AdmbenchError):
        forecasting_metrics(np.zeros((2, 6, 30)), np.zeros((2, 30, 2)))
    with pytest.raises(AdmbenchError):
        forecasting_metrics(np.zeros((2, 6, 30, 2)), np.zeros((3, 30, 2)))
    with pytest.raises(AdmbenchError):
        forecasting_metrics(np.zeros((2, 6, 30, 2)), np.zeros((2, 30, 2)), np.zeros((2, 5)))


class HalfPlane:
    """Drivable where x >= 0."""

    def on_drivable_area(self, xy: np.ndarray) -> np.ndarray:
        assert xy.ndim == 2 and xy.shape[1] == 2
        return xy[:, 0] >= 0


class Nowhere:
    def on_drivable_area(self, xy: np.ndarray) -> np.ndarray:
        return np.zeros(len(xy), dtype=bool)


def test_dac() -> None:
    f = np.ones((2, 3, 30, 2))
    f[0, 1, 29, 0] = -1.0  # scene 0: trajectory 1 leaves the drivable area at its last point
    maps = {"MIA": HalfPlane(), "PIT": Nowhere()}
    per = per_scene_dac(f, ["MIA", "PIT"], maps, k=6)
    assert per.tolist() == pytest.approx([2 / 3, 0.0])
    assert drivable_area_compliance(f, ["MIA", "MIA"], maps, k=6) == pytest.approx(5 / 6)
    assert per_scene_dac(f, ["MIA", "MIA"], maps, k=1).tolist() == [1.0, 1.0]  # first K in given order
    probs = np.array([[0.1, 0.8, 0.1], [1 / 3] * 3])
    assert per_scene_dac(f, ["MIA", "MIA"], maps, k=1, probabilities=probs).tolist() == [0.0, 1.0]
    with pytest.raises(AdmbenchError, match="no map for city"):
        per_scene_dac(f, ["MIA", "XYZ"], maps)
