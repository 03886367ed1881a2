"""Look at predictions: one scene with a model's K forecasts, as a PNG or as an MCAP for Foxglove.

The PNG is the paper's qualitative figure: lane segments in grey, every actor's observed history,
the AGENT's history and ground-truth future, and the K predicted futures shaded by probability
(the most likely one darkest), with a legend, cropped around the AGENT, axes equal. It is drawn in
the HiVT scene frame (AV at step 19, x along its heading) or in the city frame.

The MCAP is the converter's own scene file (:func:`admbench.shards.mcap.write_mcap_shard`,
lanes, tracks, per-step boxes, the exact scene message) with one more channel,
:data:`PREDICTIONS_TOPIC`: a ``foxglove.SceneUpdate`` whose entity holds one line strip per
predicted trajectory (from the AGENT's position at step 19), alpha and width by probability, the
probability in the entity metadata.

Frame algebra is the model base's (:func:`~admbench.models.base.local_to_scene`,
:func:`~admbench.models.base.scene_to_city`): nothing here re-derives a frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from admbench.data.batch import collate
from admbench.errors import AdmbenchError
from admbench.inference.forecast import FRAMES
from admbench.inference.options import PredictOptions
from admbench.inference.predict import predict_agent
from admbench.models.base import ForecastModel, scene_to_city
from admbench.scene.contract import Scene

PREDICTIONS_TOPIC = "/predictions"
FORMATS = (".png", ".mcap")
_PRED_COLOR = (0.05, 0.6, 0.25)  # green, as the paper's figure
_AGENT_HISTORY_COLOR = (0.9, 0.55, 0.0)
_GT_COLOR = (0.85, 0.1, 0.1)
_OTHER_COLOR = (0.35, 0.45, 0.7)
_LANE_COLOR = (0.72, 0.72, 0.72)


@dataclass
class ScenePrediction:
    """A scene and the AGENT's K forecasts, in the scene frame, by descending probability."""

    scene: Scene
    trajectories: np.ndarray  # float64 [K, F, 2], scene frame
    probabilities: np.ndarray  # float64 [K], sums to 1
    model: str
    sampler: str | None = None


def predict_scene(model: ForecastModel, scene: Scene, opts: PredictOptions | None = None,
                  **fields: object) -> ScenePrediction:
    """The AGENT's K forecasts for one scene (seeded), in the scene frame, by descending probability.

    ``opts`` (default :class:`PredictOptions`), with ``fields`` replaced (e.g. ``k=6, seed=7``)."""
    from dataclasses import replace

    opts = replace(opts or PredictOptions(batch_size=1), **fields)
    traj, probs = predict_agent(model, scene, opts)
    return ScenePrediction(scene, traj, probs, getattr(model, "name", type(model).__name__), opts.sampler)


# --- geometry in the chosen frame ----------------------------------------------------------------


def _to_city(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Scene-frame points [..., 2] -> city frame, via the model base's transform."""
    batch = collate([scene])
    flat = torch.from_numpy(np.ascontiguousarray(points, dtype=np.float64).reshape(1, -1, 2))
    return scene_to_city(flat, batch, batch.agent_index[:1]).numpy().reshape(points.shape)


@dataclass
class _Drawing:
    lanes: np.ndarray  # [L, 2, 2] segment end points
    tracks: np.ndarray  # [N, 50, 2] positions
    valid: np.ndarray  # bool [N, S]
    predictions: np.ndarray  # [K, F + 1, 2]: the AGENT at step now (H - 1), then the forecast


def _drawing(pred: ScenePrediction, frame: str) -> _Drawing:
    s = pred.scene
    lanes = np.stack([s.lane_positions, s.lane_positions + s.lane_vectors], axis=1).astype(np.float64)
    tracks = s.positions.astype(np.float64)
    start = np.broadcast_to(tracks[s.agent_index, s.spec.now], (len(pred.trajectories), 1, 2))
    preds = np.concatenate([start, pred.trajectories], axis=1)
    if frame == "city":
        lanes, tracks, preds = (_to_city(s, a) for a in (lanes, tracks, preds))
    return _Drawing(lanes, tracks, ~s.padding_mask, preds)


def _crop(d: _Drawing, agent: int, margin: float = 12.0, min_size: float = 40.0) -> tuple[float, float, float, float]:
    """A square window around the AGENT's track and forecasts, at least ``min_size`` metres wide."""
    pts = np.concatenate([d.tracks[agent][d.valid[agent]], d.predictions.reshape(-1, 2)])
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()), min_size) / 2
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


# --- PNG -----------------------------------------------------------------------------------------


def _shade(p: float, pmax: float) -> float:
    """Opacity of a forecast, 0.2 .. 1 by probability relative to the best; clamped, because the
    rounding of 0.2 + 0.8 p / p_max can exceed 1 and matplotlib refuses alpha > 1."""
    return min(1.0, 0.2 + 0.8 * p / pmax)


def render_png(pred: ScenePrediction, path: str | Path, frame: str = "scene", title: str | None = None,
               dpi: int = 120) -> Path:
    """Draw the qualitative figure to ``path`` (matplotlib Agg; temporary name, then rename)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from matplotlib.collections import LineCollection

    from admbench.core.atomic import write_atomic

    if frame not in FRAMES:
        raise AdmbenchError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    s, d = pred.scene, _drawing(pred, frame)
    agent, hist, now = s.agent_index, slice(0, s.spec.num_history), s.spec.now
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    ax.add_collection(LineCollection(d.lanes, colors=[_LANE_COLOR], linewidths=1.0, zorder=1, label="lanes"))
    # every other actor's observed history (segments between consecutive valid steps)
    both = d.valid[:, 1:now + 1] & d.valid[:, :now]
    both[agent] = False
    actor, step = np.nonzero(both)
    segs = np.stack([d.tracks[actor, step], d.tracks[actor, step + 1]], axis=1)
    ax.add_collection(LineCollection(segs, colors=[_OTHER_COLOR], linewidths=1.2, alpha=0.8, zorder=2,
                                     label="other actors (history)"))
    last = d.valid[:, now].copy()
    last[agent] = False
    ax.scatter(d.tracks[last, now, 0], d.tracks[last, now, 1], s=10, color=_OTHER_COLOR,
               zorder=2)
    h = d.valid[agent, hist]
    ax.plot(d.tracks[agent, hist][h, 0], d.tracks[agent, hist][h, 1], color=_AGENT_HISTORY_COLOR, lw=2.5,
            zorder=4, label="AGENT history")
    if s.y is not None:
        fut = d.valid[agent, now:]
        gt = d.tracks[agent, now:][fut]
        ax.plot(gt[:, 0], gt[:, 1], color=_GT_COLOR, lw=2.5, zorder=5, label="AGENT ground truth")
        ax.scatter(gt[-1:, 0], gt[-1:, 1], color=_GT_COLOR, marker="*", s=90, zorder=6)
    pmax = float(pred.probabilities.max())
    for i, (traj, p) in enumerate(zip(d.predictions, pred.probabilities)):
        shade = _shade(float(p), pmax)
        ax.plot(traj[:, 0], traj[:, 1], color=_PRED_COLOR, alpha=shade, lw=1.0 + 1.5 * shade, zorder=3,
                label=f"prediction {i + 1} (p={p:.2f})")
        ax.scatter(traj[-1, 0], traj[-1, 1], color=_PRED_COLOR, alpha=shade, s=18, zorder=3)
    ax.scatter(*d.tracks[agent, now], color=_AGENT_HISTORY_COLOR, s=40, zorder=6)
    x0, x1, y0, y1 = _crop(d, agent)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x (m, {frame} frame)")
    ax.set_ylabel(f"y (m, {frame} frame)")
    ax.grid(alpha=0.2)
    ax.legend(loc="upper left", fontsize=7, framealpha=0.85)
    ax.set_title(title or f"scene {s.seq_id} ({s.city}, {s.split}): {pred.model}, K={len(pred.probabilities)}",
                 fontsize=10)
    fig.tight_layout()

    def write(tmp: Path) -> None:
        fig.savefig(tmp, format="png", dpi=dpi)

    try:
        return write_atomic(Path(path), write)
    finally:
        plt.close(fig)


# --- MCAP ----------------------------------------------------------------------------------------


def predictions_update(pred: ScenePrediction, t_ns: int) -> bytes:
    """A serialised ``foxglove.SceneUpdate``: one entity ``predictions`` with K line strips (scene frame)."""
    from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
    from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from admbench.shards.mcap_schema import SCENE_FRAME

    d = _drawing(pred, "scene")
    update = SceneUpdate()
    entity = update.entities.add()
    entity.timestamp.seconds, entity.timestamp.nanos = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    entity.frame_id, entity.id, entity.frame_locked = SCENE_FRAME, "predictions", True
    meta = {"seq_id": str(pred.scene.seq_id), "model": pred.model, "sampler": str(pred.sampler or "default"),
            "probabilities": ",".join(f"{p:.4f}" for p in pred.probabilities)}
    entity.metadata.extend(KeyValuePair(key=k, value=v) for k, v in meta.items())
    pmax = float(pred.probabilities.max())
    for traj, p in zip(d.predictions, pred.probabilities):
        shade = _shade(float(p), pmax)
        line = entity.lines.add(type=LinePrimitive.LINE_STRIP, thickness=0.15 + 0.25 * shade)
        line.pose.orientation.w = 1.0
        line.color.r, line.color.g, line.color.b = _PRED_COLOR
        line.color.a = shade
        for x, y in traj:
            point = line.points.add()
            point.x, point.y = float(x), float(y)
    return update.SerializeToString()


def render_mcap(pred: ScenePrediction, path: str | Path) -> Path:
    """The scene as the converter writes it, plus :data:`PREDICTIONS_TOPIC` (temporary name, then rename)."""
    from admbench.core.atomic import make_dirs
    from admbench.shards.mcap import write_mcap_shard

    path = Path(path)
    make_dirs(path.parent)
    write_mcap_shard([pred.scene], path, visualise=True,
                     overlays={PREDICTIONS_TOPIC: lambda _i, _scene, t0: predictions_update(pred, t0)})
    return path


# --- the command's library form --------------------------------------------------------------------


def render(pred: ScenePrediction, out: str | Path, frame: str = "scene") -> Path:
    """Write ``out`` as PNG or MCAP, chosen by its suffix."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".png":
        return render_png(pred, out, frame=frame)
    if suffix == ".mcap":
        if frame != "scene":
            raise AdmbenchError("MCAP output is always in the scene frame (Foxglove has /tf to the map)", out)
        return render_mcap(pred, out)
    raise AdmbenchError(f"output must end in {' or '.join(FORMATS)}", out)


def scene_key(scene: int | str) -> int:
    """The shards' seq id of ``scene``: an int (or its digits), or an Argoverse 2 scenario id (UUID)."""
    from admbench.datasets.argoverse2.scenario import seq_id_of

    text = str(scene).strip()
    return int(text) if text.lstrip("-").isdigit() else seq_id_of(text)


def render_checkpoint(checkpoint: str | Path, shards: str | Path, seq_id: int | str, out: str | Path, *,
                      split: str = "val", frame: str = "scene", opts: PredictOptions | None = None) -> Path:
    """``admbench render``: load the checkpoint (or ``cv``), read scene ``seq_id`` of ``shards/<split>``,
    predict its AGENT with ``opts`` (K, sampler, steps, seed, device) and write ``out`` (.png or .mcap)."""
    from dataclasses import replace

    from admbench.core.device import resolve_device
    from admbench.core.lock import output_lock
    from admbench.inference.load import load_model_or_baseline
    from admbench.shards.shardset import ShardSet

    if Path(out).suffix.lower() not in FORMATS:
        raise AdmbenchError(f"output must end in {' or '.join(FORMATS)}", out)
    with output_lock(out, "admbench render"):
        opts = opts or PredictOptions()
        opts = replace(opts, device=resolve_device(opts.device))
        opts.check()
        shardset = ShardSet.open(shards)
        model, _ = load_model_or_baseline(checkpoint, opts.device, shards=shardset)
        (scene,) = shardset.load_scenes(split, [scene_key(seq_id)])
        return render(predict_scene(model, scene, opts), out, frame=frame)
