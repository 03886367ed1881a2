"""Run a model over a split's scenes and score its forecasts with the official metrics.

The chain is: scenes (from shards, or in memory) -> optional history noise (the converter's own
``perturb_history`` + ``build_scene``, so a noisy scene is framed exactly as a converted one) ->
batches -> ``model.predict`` -> forecasts in the city frame -> :mod:`admbench.metrics.argoverse1`.

Metrics are computed in the **city frame** against the scene's clean raw future
(``Scene.city_positions``): ADE/FDE are rigid-invariant, so this equals the local-frame numbers for
clean inputs, and it stays correct when noise moves the scene and actor frames (the noisy scene's
frames are used to bring its forecasts back to the city, the ground truth is never perturbed).

Forecasts are stored sorted by descending probability (stable), so "the first K" and "the top K by
probability" are the same trajectories for every metric, DAC included, as on the leaderboard.
"""

from __future__ import annotations

import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from admbench.data.batch import Batch, collate
from admbench.errors import AdmbenchError
from admbench.metrics.argoverse1 import LEADERBOARD_KS, PROB_METRIC_NAMES, per_scene_dac, per_scene_metrics
from admbench.models.base import ForecastModel, local_to_scene, scene_to_city
from admbench.scene.contract import NUM_HISTORY, NUM_STEPS, Scene

AGENT_MODES = ("focal", "all")


@dataclass
class EvalOptions:
    """How to run and score a model (defaults: the leaderboard's K=6, focal AGENT only)."""

    k: int = 6
    sampler: str | None = None  # adm | ddpm | ddim for the diffusion models; None: the model's default
    steps: int | None = None
    agents: str = "focal"  # focal: each scene's AGENT; all: every actor with a full 30-step future
    noise_std: float = 0.0  # metres, N(0, std^2) on observed city positions (needs maps)
    batch_size: int = 32
    seed: int = 2022
    device: str = "cpu"
    max_scenes: int | None = None

    def check(self) -> None:
        if self.agents not in AGENT_MODES:
            raise AdmbenchError(f"agents must be one of {AGENT_MODES}, got {self.agents!r}")
        if self.k < 1:
            raise AdmbenchError(f"k must be >= 1, got {self.k}")
        if self.batch_size < 1:
            raise AdmbenchError(f"batch size must be >= 1, got {self.batch_size}")
        if not (self.noise_std >= 0 and math.isfinite(self.noise_std)):
            raise AdmbenchError(f"noise std must be a finite number >= 0, got {self.noise_std}")


@dataclass
class Predictions:
    """A forecasts per actor, concatenated over all batches (A rows)."""

    seq_id: np.ndarray  # int64 [A]
    city: list[str]  # [A]
    track_id: list[str]  # [A]
    actor: np.ndarray  # int64 [A], index of the actor within its scene
    is_focal: np.ndarray  # bool [A]
    trajectories: np.ndarray  # float64 [A, K, 30, 2], city frame, by descending probability
    probabilities: np.ndarray | None  # float64 [A, K] as the model gave them (None: no ranking)
    ground_truth: np.ndarray | None  # float64 [A, 30, 2], clean city-frame future (None: test split)
    has_ground_truth: np.ndarray  # bool [A], all 30 future steps observed
    seconds: float = 0.0  # wall time spent inside model.predict

    @property
    def num_actors(self) -> int:
        return int(self.seq_id.shape[0])


@dataclass
class EvalResult:
    """What :func:`evaluate` returns: predictions, one metrics row per scored actor, and a summary."""

    predictions: Predictions
    per_actor: Any  # polars.DataFrame
    summary: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# prediction


def select_actors(batch: Batch, agents: str) -> torch.Tensor:
    """Batch-global actor indices to forecast: each scene's AGENT, or every actor present at step 19
    with all 30 future steps (the actors the training loss and ``--agents all`` score)."""
    if agents == "focal":
        return batch.agent_index
    return torch.nonzero(~batch.padding_mask[:, NUM_HISTORY - 1:].any(dim=1)).flatten()


def _noisy(scenes: Sequence[Scene], std: float, rng: np.random.Generator, city_map: Any) -> list[Scene]:
    """The converter's path: RawScene -> noise on the 20 observed steps -> HiVT framing again."""
    from admbench.scene.frames import build_scene, perturb_history, raw_from_scene

    return [build_scene(perturb_history(raw_from_scene(s), std, rng), city_map, s.split) for s in scenes]


def _chunks(scenes: Iterable[Scene], size: int) -> Iterator[list[Scene]]:
    chunk: list[Scene] = []
    for scene in scenes:
        chunk.append(scene)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def forecast_batch(model: ForecastModel, batch: Batch, actor_index: torch.Tensor, opts: EvalOptions,
                   generator: torch.Generator | None) -> tuple[np.ndarray, np.ndarray | None, torch.Tensor]:
    """``(city-frame forecasts [A,K,30,2] by descending probability, probabilities [A,K] | None,
    actor_index)`` for one batch already on the model's device."""
    fc = model.predict(batch, k=opts.k, actor_index=actor_index, sampler=opts.sampler, steps=opts.steps,
                       generator=generator)
    city = scene_to_city(local_to_scene(fc, batch), batch, fc.actor_index).cpu().numpy()
    probs = None if fc.probabilities is None else fc.probabilities.detach().double().cpu().numpy()
    if probs is not None:
        order = np.argsort(-probs, axis=1, kind="stable")
        city = np.take_along_axis(city, order[:, :, None, None], axis=1)
        probs = np.take_along_axis(probs, order, axis=1)
    return city, probs, fc.actor_index


def predict(
    model: ForecastModel,
    scenes: Iterable[Scene],
    opts: EvalOptions,
    city_map: Any = None,
    progress: Callable[[int], None] | None = None,
) -> Predictions:
    """Forecasts for the selected actors of every scene, in the city frame (see module docstring)."""
    opts.check()
    if opts.noise_std > 0 and city_map is None:
        raise AdmbenchError("--noise-std needs the HD map (--maps): noisy scenes are framed again")
    device = torch.device(opts.device)
    model.eval().to(device)
    gen = torch.Generator(device=device)
    gen.manual_seed(opts.seed)
    rng = np.random.default_rng(opts.seed)
    parts: dict[str, list] = {k: [] for k in ("seq", "city", "track", "actor", "focal", "traj", "prob", "gt", "has")}
    seconds = 0.0
    if opts.max_scenes is not None:
        scenes = itertools.islice(scenes, opts.max_scenes)
    for chunk in _chunks(scenes, opts.batch_size):
        inputs = _noisy(chunk, opts.noise_std, rng, city_map) if opts.noise_std > 0 else chunk
        batch = collate(inputs).to(device)
        idx = select_actors(batch, opts.agents)
        if idx.numel() == 0:
            continue
        _sync(device)
        t0 = time.perf_counter()
        city, probs, idx = forecast_batch(model, batch, idx, opts, gen)
        _sync(device)
        seconds += time.perf_counter() - t0
        _collect(parts, chunk, batch, idx.cpu().numpy(), city, probs)
        if progress is not None:
            progress(len(chunk))
    if not parts["seq"]:
        raise AdmbenchError("no scenes (or no actors to forecast) to evaluate")
    has_probs = all(p is not None for p in parts["prob"])
    has_gt = all(g is not None for g in parts["gt"])
    return Predictions(
        seq_id=np.concatenate(parts["seq"]),
        city=[c for part in parts["city"] for c in part],
        track_id=[t for part in parts["track"] for t in part],
        actor=np.concatenate(parts["actor"]),
        is_focal=np.concatenate(parts["focal"]),
        trajectories=np.concatenate(parts["traj"]),
        probabilities=np.concatenate(parts["prob"]) if has_probs else None,
        ground_truth=np.concatenate(parts["gt"]) if has_gt else None,
        has_ground_truth=np.concatenate(parts["has"]) if has_gt else np.zeros(sum(map(len, parts["seq"])), bool),
        seconds=seconds,
    )


def _collect(parts: dict[str, list], clean: Sequence[Scene], batch: Batch, idx: np.ndarray, city: np.ndarray,
             probs: np.ndarray | None) -> None:
    ptr = batch.actor_ptr.cpu().numpy()
    scene_of = batch.actor_scene.cpu().numpy()[idx]
    local = idx - ptr[scene_of]
    agent = batch.agent_index.cpu().numpy()
    parts["seq"].append(batch.seq_id.cpu().numpy()[scene_of])
    parts["city"].append(np.asarray(batch.city)[scene_of].tolist())
    parts["track"].append(np.concatenate([np.asarray(s.track_ids, dtype=object) for s in clean])[idx].tolist())
    parts["actor"].append(local.astype(np.int64))
    parts["focal"].append(idx == agent[scene_of])
    parts["traj"].append(city)
    parts["prob"].append(probs)
    if all(len(s.timestamps) >= NUM_STEPS for s in clean):
        pos = np.concatenate([s.city_positions[:, NUM_HISTORY:NUM_STEPS] for s in clean])  # clean, raw
        val = np.concatenate([s.valid[:, NUM_HISTORY:NUM_STEPS] for s in clean])
        parts["gt"].append(pos[idx].astype(np.float64))
        parts["has"].append(val[idx].all(axis=1))
    else:
        parts["gt"].append(None)
        parts["has"].append(np.zeros(len(idx), dtype=bool))


# ---------------------------------------------------------------------------------------------
# scoring


def leaderboard_ks(k: int) -> tuple[int, ...]:
    """The leaderboard's K=1, 3, 6 that fit under the model's K, and K itself."""
    return tuple(sorted({kk for kk in LEADERBOARD_KS if kk <= k} | {k}))


def score(pred: Predictions, ks: Sequence[int] | None = None, city_maps: Mapping[str, Any] | None = None,
          miss_threshold: float = 2.0) -> tuple[Any, dict[str, dict[str, float]]]:
    """Per-actor metrics (polars DataFrame, one row per actor with a full future) and their means:
    ``{"K=1": {...}, "K=3": {...}, "K=6": {...}}`` (p-/brier- at every K when the model ranks its
    forecasts; DAC when ``city_maps`` is given)."""
    import polars as pl

    if pred.ground_truth is None:
        raise AdmbenchError("this split has no future to score against (the test split never does)")
    ks = tuple(ks) if ks is not None else leaderboard_ks(pred.trajectories.shape[1])
    keep = pred.has_ground_truth
    if not keep.any():
        raise AdmbenchError("no forecast actor has a complete 30-step future to score against")
    f, gt = pred.trajectories[keep], pred.ground_truth[keep]
    p = None if pred.probabilities is None else pred.probabilities[keep]
    cities = [c for c, k in zip(pred.city, keep) if k]
    cols: dict[str, Any] = {
        "seq_id": pred.seq_id[keep],
        "city": cities,
        "track_id": [t for t, k in zip(pred.track_id, keep) if k],
        "actor": pred.actor[keep],
        "is_focal": pred.is_focal[keep],
    }
    summary: dict[str, dict[str, float]] = {}
    for k in ks:
        per = per_scene_metrics(f, gt, p, k=k, miss_threshold=miss_threshold)
        names = ["minADE", "minFDE", "MR", *(PROB_METRIC_NAMES if p is not None else ())]
        if city_maps is not None:
            per["DAC"] = per_scene_dac(f, cities, city_maps, k=k, probabilities=p)
            names.append("DAC")
        for name in names:
            cols[f"{name}_K{k}"] = per[name]
        cols[f"best_index_K{k}"] = per["best_index"]
        summary[f"K={k}"] = {name: float(per[name].mean()) for name in names}
    return pl.DataFrame(cols), summary


def evaluate(
    model: ForecastModel,
    scenes: Iterable[Scene],
    opts: EvalOptions | None = None,
    city_map: Any = None,
    ks: Sequence[int] | None = None,
    progress: Callable[[int], None] | None = None,
) -> EvalResult:
    """Predict and score: the library form of ``admbench eval`` (``city_map``: an HDMap, needed for
    DAC and for ``noise_std > 0``)."""
    opts = opts or EvalOptions()
    pred = predict(model, scenes, opts, city_map=city_map, progress=progress)
    per_actor, metrics = score(pred, ks, city_maps=city_map)
    summary: dict[str, Any] = {
        "model": getattr(model, "name", type(model).__name__),
        "num_scenes": int(len(np.unique(pred.seq_id))),
        "num_actors": int(pred.num_actors),
        "num_scored": int(pred.has_ground_truth.sum()),
        "options": asdict(opts),
        "metrics": metrics,
        "predict_seconds": pred.seconds,
    }
    if opts.agents == "all":
        focal = per_actor.filter(per_actor["is_focal"])
        summary["metrics_focal"] = {
            key: {m: float(focal[f"{m}_K{key[2:]}"].mean()) for m in vals} for key, vals in metrics.items()
        } if focal.height else {}
    return EvalResult(pred, per_actor, summary)


# ---------------------------------------------------------------------------------------------
# shards, checkpoints and files

from admbench.core.atomic import write_atomic  # noqa: E402
from admbench.core.device import resolve_device  # noqa: E402
from admbench.maps.load import load_city_maps  # noqa: E402
from admbench.shards.shardset import ShardSet  # noqa: E402


def load_model_or_baseline(checkpoint: str | Path, device: str) -> tuple[ForecastModel, dict[str, Any]]:
    """A checkpoint path, or the name of a zoo model that needs no training (``cv``)."""
    from admbench.models.checkpoint import load_model

    spec = str(checkpoint)
    if not Path(spec).exists() and spec in ("cv", "constant-velocity"):
        from admbench.models.checkpoint import build_model_from_dict

        model = build_model_from_dict(spec, {})
        model.to(device).eval()
        return model, {"model_name": model.name, "stage": 0, "checkpoint": None}
    return load_model(spec, device=device)


def _progress_bar(total: int | None, desc: str):
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="scene", disable=not sys.stderr.isatty(), leave=False)




def evaluate_checkpoint(
    checkpoint: str | Path,
    shards: str | Path,
    split: str = "val",
    opts: EvalOptions | None = None,
    maps: str | Path | None = None,
    out: str | Path | None = None,
    command: str | None = None,
) -> EvalResult:
    """``admbench eval``: load, run over ``shards/<split>``, score, and (with ``out``) write
    ``per_actor.parquet``, ``summary.json`` and ``summary.md`` there."""
    opts = opts or EvalOptions()
    opts.device = resolve_device(opts.device)
    shardset = ShardSet.open(shards)
    model, meta = load_model_or_baseline(checkpoint, opts.device)
    shardset.check_model(model, checkpoint)
    city_map = load_city_maps(maps)
    total = shardset.num_scenes(split)
    if opts.max_scenes is not None:
        total = min(total, opts.max_scenes)
    with _progress_bar(total, f"eval {split}") as bar:
        result = evaluate(model, shardset.iter_scenes(split), opts, city_map=city_map, progress=bar.update)
    result.summary.update(_provenance(checkpoint, meta, shards, split, maps, command, opts.device))
    if out is not None:
        write_eval_outputs(result, Path(out))
    return result


def _provenance(checkpoint, meta, shards, split, maps, command, device) -> dict[str, Any]:
    from admbench.core.provenance import machine_description, provenance

    return {
        "checkpoint": str(checkpoint) if meta.get("checkpoint", True) is not None else f"{checkpoint} (no checkpoint)",
        "checkpoint_stage": meta.get("stage"),
        "checkpoint_step": meta.get("step"),
        "shards": str(shards),
        "split": split,
        "maps": None if maps is None else str(maps),
        "device": device,
        "machine": machine_description(),
        "command": command,
        **provenance(),
    }




def summary_markdown(summary: Mapping[str, Any]) -> str:
    """The summary as a small Markdown report (metrics by K, then how they were produced)."""
    metrics: Mapping[str, Mapping[str, float]] = summary["metrics"]
    names = list(next(iter(metrics.values())))
    opts = summary.get("options", {})
    lines = [
        f"# Evaluation: {summary.get('model')} on {summary.get('split', '?')}",
        "",
        f"{summary['num_scenes']} scenes, {summary['num_scored']} actors scored "
        f"(agents: {opts.get('agents')}, sampler: {opts.get('sampler') or 'model default'}, "
        f"steps: {opts.get('steps') or 'default'}, noise std: {opts.get('noise_std')} m). "
        "Official Argoverse 1 definitions; K = top-K by probability.",
        "",
        "| K | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, vals in metrics.items():
        lines.append(f"| {key[2:]} | " + " | ".join(f"{vals[n]:.4f}" for n in names) + " |")
    machine = summary.get("machine", {})
    lines += [
        "",
        f"- checkpoint: `{summary.get('checkpoint')}`",
        f"- device: {summary.get('device')} ({machine.get('cuda_device') or machine.get('cpu')})",
        f"- command: `{summary.get('command')}`",
        f"- admbench {summary.get('admbench_version')} at {summary.get('git_revision')}",
    ]
    return "\n".join(lines) + "\n"


def write_eval_outputs(result: EvalResult, out: Path) -> dict[str, Path]:
    """``per_actor.parquet``, ``summary.json`` and ``summary.md`` under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "parquet": write_atomic(out / "per_actor.parquet", lambda p: result.per_actor.write_parquet(p)),
        "json": write_atomic(out / "summary.json",
                             lambda p: p.write_text(json.dumps(result.summary, indent=2, default=str) + "\n")),
        "markdown": write_atomic(out / "summary.md", lambda p: p.write_text(summary_markdown(result.summary))),
    }
    return paths


def write_submission_for_checkpoint(
    checkpoint: str | Path,
    shards: str | Path,
    out: str | Path,
    split: str = "test",
    opts: EvalOptions | None = None,
) -> Path:
    """``admbench submit``: the focal AGENT's K forecasts (city frame, with probabilities) for every
    scene of ``split``, written as a leaderboard h5 to ``out``."""
    from admbench.submission.argoverse1_h5 import write_submission_h5

    opts = opts or EvalOptions()
    opts.agents = "focal"
    opts.device = resolve_device(opts.device)
    shardset = ShardSet.open(shards)
    model, _ = load_model_or_baseline(checkpoint, opts.device)
    shardset.check_model(model, checkpoint)
    with _progress_bar(shardset.num_scenes(split), f"predict {split}") as bar:
        pred = predict(model, shardset.iter_scenes(split), opts, progress=bar.update)
    order = np.argsort(pred.seq_id, kind="stable")
    traj = {int(pred.seq_id[i]): pred.trajectories[i] for i in order}
    probs = None
    if pred.probabilities is not None:
        p = pred.probabilities / pred.probabilities.sum(axis=1, keepdims=True)
        probs = {int(pred.seq_id[i]): p[i] for i in order}
    return write_submission_h5(traj, probs, out)
