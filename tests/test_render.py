"""admbench render: PNG and MCAP of a scene with a tiny trained ADM's predictions, on a tiny synthetic
shard set; the MCAP read back with the mcap package alone (predictions channel, line strips)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from admbench.errors import AdmbenchError
from admbench.shards.mcap_schema import LANES_TOPIC, SCENE_FRAME, SCENE_TOPIC

TINY = {"hidden": 16, "num_heads": 2, "num_temporal_layers": 1, "num_global_layers": 1, "denoiser_layers": 1,
        "denoiser_heads": 2, "estimator_enc_width": 16, "estimator_dec_width": 32, "radius": 20.0}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 24-scene synthetic city, converted, and a two-stage tiny ADM trained for 1 + 1 steps."""
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.datasets.synth import write_synthetic_root
    from admbench.training import train

    base = tmp_path_factory.mktemp("render")
    root, shards = base / "root", base / "shards"
    write_synthetic_root(root, 24, seed=3, split_fractions=(0.5, 0.3, 0.2))
    convert([root], root / "map_files", shards,
            ConvertOptions(splits=("train", "val", "test"), formats=("parquet",), progress=False,
                           radius=TINY["radius"]))  # the model's radius: a model is refused on other shards
    cfg = {"epochs": 1, "batch_size": 4, "max_steps": 1, "val_split": None, "checkpoint_every": 0,
           "progress": False, "device": "cpu"}
    train(shards, base / "run", stage=1, model="adm", model_config=TINY, config=cfg)
    train(shards, base / "run", stage=2, init_from=base / "run" / "stage1.pt", config=cfg)
    return {"shards": shards, "ckpt": base / "run" / "stage2.pt", "base": base}


def _val_ids(shards: Path) -> list[int]:
    from admbench.shards.shardset import ShardSet

    return sorted(ShardSet.open(shards).seq_ids("val"))


def _pixels_of(image: np.ndarray, rgb: tuple[float, float, float], tol: float = 0.02) -> int:
    """How many pixels of a decoded RGBA PNG have this colour (drawn at full opacity)."""
    return int((np.abs(image[..., :3] - np.asarray(rgb)).max(-1) < tol).sum())


def test_png_scene_and_city_frame(tiny: dict[str, Path], tmp_path: Path) -> None:
    from matplotlib.image import imread

    from admbench.render import _GT_COLOR, _PRED_COLOR, render_checkpoint

    sid = _val_ids(tiny["shards"])[0]
    images = {}
    for frame in ("scene", "city"):
        out = render_checkpoint(tiny["ckpt"], tiny["shards"], sid, tmp_path / f"{frame}.png", frame=frame)
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        images[frame] = imread(out)
        assert images[frame].shape == (768, 768, 4)  # 6.4 in at 120 dpi
        # the predictions (the best one at full opacity) and the val scene's ground truth are drawn
        assert _pixels_of(images[frame], _PRED_COLOR) > 50, frame
        assert _pixels_of(images[frame], _GT_COLOR) > 50, frame
    assert not np.array_equal(images["scene"], images["city"])  # two frames, two drawings
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city.png", "scene.png"]  # no temporaries left


def test_predictions_sorted_and_in_scene_frame(tiny: dict[str, Path]) -> None:
    from admbench.inference.options import PredictOptions
    from admbench.inference.predict import predict
    from admbench.models.checkpoint import load_model
    from admbench.render import _to_city, predict_scene
    from admbench.shards.shardset import ShardSet

    model, _ = load_model(tiny["ckpt"])
    (scene,) = ShardSet.open(tiny["shards"]).load_scenes("val", _val_ids(tiny["shards"])[:1])
    pred = predict_scene(model, scene, k=6, seed=7)
    assert pred.trajectories.shape == (6, 30, 2)
    assert np.all(np.diff(pred.probabilities) <= 0) and abs(pred.probabilities.sum() - 1) < 1e-6
    # the same forecasts as evaluation's city-frame ones (same seed, same sampler), once brought to the city
    ref = predict(model, [scene], PredictOptions(k=6, seed=7, batch_size=1))
    np.testing.assert_allclose(_to_city(scene, pred.trajectories), ref.trajectories[0], atol=1e-3)


def test_mcap_has_the_scene_and_a_predictions_channel(tiny: dict[str, Path], tmp_path: Path) -> None:
    from admbench.cli import cli
    from admbench.render import PREDICTIONS_TOPIC

    sid = _val_ids(tiny["shards"])[1]
    out = tmp_path / "scene.mcap"
    res = CliRunner().invoke(cli, ["render", "--checkpoint", str(tiny["ckpt"]), "--shards", str(tiny["shards"]),
                                   "--scene", str(sid), "--out", str(out), "--k", "6"])
    assert res.exit_code == 0, res.output
    with open(out, "rb") as f:
        reader = make_reader(f)
        topics = {c.topic: c for c in reader.get_summary().channels.values()}
        assert {PREDICTIONS_TOPIC, SCENE_TOPIC, LANES_TOPIC} <= set(topics)
        msgs = [(s, m) for s, _c, m in reader.iter_messages(topics=[PREDICTIONS_TOPIC])]
    assert len(msgs) == 1
    schema, msg = msgs[0]
    assert schema.name == "foxglove.SceneUpdate"
    update = SceneUpdate.FromString(msg.data)
    (entity,) = update.entities
    assert entity.frame_id == SCENE_FRAME and entity.id == "predictions"
    meta = {kv.key: kv.value for kv in entity.metadata}
    assert meta["seq_id"] == str(sid)
    probs = [float(p) for p in meta["probabilities"].split(",")]
    assert len(probs) == 6 and abs(sum(probs) - 1) < 1e-3
    assert len(entity.lines) == 6
    for line in entity.lines:
        assert line.type == line.LINE_STRIP and len(line.points) == 31  # step 19 + 30 future steps


def test_bad_output_and_missing_scene(tiny: dict[str, Path], tmp_path: Path) -> None:
    from admbench.render import render_checkpoint

    with pytest.raises(AdmbenchError, match="must end in"):
        render_checkpoint(tiny["ckpt"], tiny["shards"], _val_ids(tiny["shards"])[0], tmp_path / "x.jpg")
    with pytest.raises(AdmbenchError, match="not in split"):
        render_checkpoint(tiny["ckpt"], tiny["shards"], 10**9, tmp_path / "x.png")
    from admbench.cli import cli

    res = CliRunner().invoke(cli, ["render", "--checkpoint", "cv", "--shards", str(tiny["shards"]), "--scene",
                                   str(_val_ids(tiny["shards"])[0]), "--out", str(tmp_path / "cv.png")])
    assert res.exit_code == 0, res.output
    from matplotlib.image import imread

    from admbench.render import _PRED_COLOR

    assert _pixels_of(imread(tmp_path / "cv.png"), _PRED_COLOR) > 50  # constant velocity's forecasts drawn


def test_png_shading_never_exceeds_full_opacity(tiny: dict[str, Path], tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """0.2 + 0.8 * p / p_max rounds to 1.0000000000000002 for some p_max (near-uniform modes, as an
    undertrained model gives) and matplotlib refuses alpha > 1: the render must clamp it, in the PNG
    and in the MCAP's line colours."""
    import dataclasses

    from matplotlib.axes import Axes
    from matplotlib.image import imread

    from admbench.models.checkpoint import load_model
    from admbench.render import predict_scene, predictions_update, render_png
    from admbench.shards.shardset import ShardSet

    model, _ = load_model(tiny["ckpt"])
    (scene,) = ShardSet.open(tiny["shards"]).load_scenes("val", _val_ids(tiny["shards"])[:1])
    pred = predict_scene(model, scene, k=6, seed=7)
    top = 0.1884592296148074  # a p_max for which the unclamped shade exceeds 1
    pred = dataclasses.replace(pred, probabilities=np.array([top] + [(1 - top) / 5] * 5))
    alphas: list[float] = []
    plot = Axes.plot

    def spy(self, *args, **kwargs):  # noqa: ANN001, ANN202
        if str(kwargs.get("label", "")).startswith("prediction"):
            alphas.append(kwargs["alpha"])
        return plot(self, *args, **kwargs)

    monkeypatch.setattr(Axes, "plot", spy)
    out = render_png(pred, tmp_path / "p.png")
    assert imread(out).shape == (768, 768, 4)
    assert len(alphas) == 6 and alphas[0] == 1.0 and all(0.2 <= a <= 1.0 for a in alphas)
    entity = SceneUpdate.FromString(predictions_update(pred, 0)).entities[0]
    mcap_alphas = [line.color.a for line in entity.lines]
    assert mcap_alphas[0] == 1.0 and all(0.2 <= a <= 1.0 for a in mcap_alphas)
