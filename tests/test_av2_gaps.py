"""Focal tracks that miss steps: read (equal to av2's loader), converted, masked in the losses, scored
by QCNet's rule (checked against av2's own ADE/FDE on the valid steps), left out and counted when the
whole future is masked."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
import torch

from admbench.convert.convert import ConvertOptions, convert
from admbench.data.batch import collate
from admbench.datasets.argoverse2.layout import split_folders
from admbench.datasets.argoverse2.scenario import read_av2_scenario
from admbench.errors import AdmbenchError
from admbench.evaluation.evaluate import evaluate
from admbench.inference.options import PredictOptions
from admbench.metrics import argoverse2 as m2
from admbench.models.config import CVConfig
from admbench.models.cv import ConstantVelocity
from admbench.models.losses import laplace_nll, summed_l2
from admbench.models.targets import local_future
from admbench.scene.spec import ARGOVERSE2
from admbench.shards.shardset import ShardSet
from tests.av2_support import real_av2_root

END = list(range(104, 110))  # six steps at the end: 104 of 110 observations (val 0215552f... of av2-api #47)
MIDDLE = list(range(70, 75))


def gapped_copy(tmp_path: Path, split: str, drop: list[int], name: str = "av2") -> tuple[Path, Path]:
    """A copy of the real ``split`` scenario (under ``tmp_path/name/split``) whose focal track lacks ``drop``."""
    (files,) = split_folders(real_av2_root(), split)
    folder = tmp_path / name / split / files.scenario_id
    shutil.copytree(files.scenario.parent, folder)
    table = pq.read_table(files.scenario)
    focal = pc.equal(table.column("track_id"), table.column("focal_track_id"))
    gone = pc.is_in(table.column("timestep"), value_set=pa.array(drop, "int64"))
    pq.write_table(table.filter(pc.invert(pc.and_(focal, gone))), folder / files.scenario.name)
    return tmp_path / name, folder / files.scenario.name


@pytest.mark.parametrize("split", ["train", "val", "sample"])
@pytest.mark.parametrize("drop", [END, MIDDLE, END + MIDDLE, [49]], ids=["end", "middle", "both", "now"])
def test_read_equals_av2_loader(tmp_path: Path, drop: list[int], split: str) -> None:
    _, path = gapped_copy(tmp_path, split, drop)
    ours = read_av2_scenario(path, split=split)
    f = ours.focal_index
    assert not ours.valid[f, drop].any() and int(ours.valid[f].sum()) == 110 - len(drop)
    ser = pytest.importorskip("av2.datasets.motion_forecasting.scenario_serialization")
    ref = ser.load_argoverse_scenario_parquet(path)
    (track,) = [t for t in ref.tracks if t.track_id == ref.focal_track_id]
    steps = np.array([s.timestep for s in track.object_states])
    np.testing.assert_array_equal(np.flatnonzero(ours.valid[f]), steps)
    np.testing.assert_array_equal(ours.positions[f, steps], np.array([s.position for s in track.object_states]))


def test_refused_cases(tmp_path: Path) -> None:
    """No observed row at all (train), or no row at step 49 in the test split: one line naming the file."""
    _, path = gapped_copy(tmp_path, "train", list(range(50)))
    with pytest.raises(AdmbenchError, match="no row in the observed window") as err:
        read_av2_scenario(path, split="train")
    assert str(err.value).startswith(str(path))
    _, path = gapped_copy(tmp_path, "test", [49], name="t")
    with pytest.raises(AdmbenchError, match="no row at timestep 49"):
        read_av2_scenario(path, split="test")
    _, path = gapped_copy(tmp_path, "test", [10, 11], name="t2")
    assert not read_av2_scenario(path, split="test").valid[:, 10].all()


def _converted(tmp_path: Path, drop: list[int]):
    root, _ = gapped_copy(tmp_path, "val", drop)
    convert([root], None, tmp_path / "out", ConvertOptions(dataset="av2", progress=False))  # default flags
    (scene,) = list(ShardSet.open(tmp_path / "out").iter_scenes("val"))
    return scene


def test_converts_by_default_and_masks(tmp_path: Path) -> None:
    scene = _converted(tmp_path, END + MIDDLE)
    a, hist = scene.agent_index, ARGOVERSE2.num_history
    assert not scene.valid[a, END + MIDDLE].any() and scene.valid[a, 60]
    assert scene.padding_mask[a, END + MIDDLE].all() and not scene.padding_mask[a, :hist].any()
    fut = [t - hist for t in END + MIDDLE]
    assert (scene.y[a, fut] == 0).all()
    y, mask = local_future(collate([scene]))
    assert not mask[a, fut].any() and int(mask[a].sum()) == 60 - len(fut)
    # the losses ignore whatever stands at a masked step
    traj = torch.randn(y.shape[0], 6, 60, 2, dtype=y.dtype)
    moved = y.clone()
    moved[a, fut] += 100.0
    assert torch.equal(summed_l2(traj, y, mask), summed_l2(traj, moved, mask))
    scale = torch.ones_like(y)
    assert torch.equal(laplace_nll(traj[:, 0], scale, y, mask), laplace_nll(traj[:, 0], scale, moved, mask))


def test_metrics_on_gaps_match_av2_on_valid_steps() -> None:
    """QCNet's rule: ADE over the valid steps, FDE at the last valid one; av2's compute_ade/compute_fde
    on the same steps give the same numbers."""
    metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")
    rng = np.random.default_rng(3)
    s, k, h = 5, 6, 60
    f = rng.normal(size=(s, k, h, 2)).cumsum(axis=2)
    gt = rng.normal(size=(s, h, 2)).cumsum(axis=1)
    valid = np.ones((s, h), bool)
    valid[0, 54:] = False
    valid[1, 20:25] = False
    valid[2, 20:25] = valid[2, 50:] = False
    valid[3, 1:] = False
    per = m2.per_scenario_metrics(f, gt, k=k, valid=valid)
    for i in range(s):
        steps = np.flatnonzero(valid[i])
        ade = metrics.compute_ade(f[i][:, steps], gt[i][steps])
        fde = metrics.compute_fde(f[i][:, steps], gt[i][steps])
        assert per["minADE"][i] == pytest.approx(ade.min(), abs=1e-12)
        assert per["minFDE"][i] == pytest.approx(fde.min(), abs=1e-12)
        assert per["minADE@FDE"][i] == pytest.approx(ade[np.argmin(fde)], abs=1e-12)
        assert per["MR"][i] == float(fde.min() > 2.0)
    full = m2.per_scenario_metrics(f, gt, k=k)
    same = m2.per_scenario_metrics(f, gt, k=k, valid=np.ones((s, h), bool))
    for name in ("minADE", "minFDE", "MR"):
        np.testing.assert_array_equal(full[name], same[name])
    with pytest.raises(AdmbenchError, match="no valid future step"):
        m2.per_scenario_metrics(f, gt, k=k, valid=np.zeros((s, h), bool))


def _cv() -> ConstantVelocity:
    return ConstantVelocity(CVConfig(num_history=ARGOVERSE2.num_history, num_future=ARGOVERSE2.num_future))


def test_eval_scores_gapped_focal_on_valid_steps(tmp_path: Path) -> None:
    scene = _converted(tmp_path, END + MIDDLE)
    result = evaluate(_cv(), [scene], PredictOptions(k=6, device="cpu"))
    assert result.summary["num_scored"] == 1 and result.summary["num_left_out"] == 0
    p = result.predictions
    target = p.ground_truth_valid[0]
    steps = np.flatnonzero(target)
    err = np.linalg.norm(p.trajectories[0][:, steps] - p.ground_truth[0, steps][None], axis=-1)
    assert result.summary["metrics"]["K=6"]["minFDE"] == pytest.approx(err[:, -1].min(), abs=1e-9)
    assert result.summary["metrics"]["K=6"]["minADE"] == pytest.approx(err.mean(axis=1).min(), abs=1e-9)


def test_focal_missing_now_is_left_out_and_counted(tmp_path: Path) -> None:
    """A focal track without a row at step 49: HiVT's framing (and QCNet's predict mask) masks its
    whole future, so it trains nothing and the metrics leave it out, with the count in the summary."""
    scene = _converted(tmp_path, [49])
    a = scene.agent_index
    assert scene.padding_mask[a, ARGOVERSE2.num_history:].all()
    with pytest.raises(AdmbenchError, match="no forecast actor has a valid future step"):
        evaluate(_cv(), [scene], PredictOptions(k=6, device="cpu"))
    other = _converted(tmp_path / "b", END)
    result = evaluate(_cv(), [scene, other], PredictOptions(k=6, device="cpu"))
    assert result.summary["num_scored"] == 1 and result.summary["num_left_out"] == 1
    from admbench.evaluation.outputs import summary_markdown

    assert "1 forecast actor(s) left out of the metrics" in summary_markdown(result.summary)
