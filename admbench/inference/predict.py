"""Forecasts for many scenes: scenes -> optional history noise -> batches -> city-frame forecasts.

Noise goes through the converter's own path (``perturb_history`` + ``build_scene``), so a noisy
scene is framed exactly as a converted one; the noisy scene's frames bring its forecasts back to
the city, while the ground truth kept beside them is the clean raw future
(``Scene.city_positions``), never perturbed.

Forecasts are stored sorted by descending probability (stable), so "the first K" and "the top K
by probability" are the same trajectories for every metric, DAC included, as on the leaderboard.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from admbench.core.device import resolve_device
from admbench.core.progress import count_scenes
from admbench.data.batch import Batch, collate
from admbench.errors import AdmbenchError
from admbench.inference.forecast import BatchForecast, forecast_batch, select_actors, sync
from admbench.inference.options import PredictOptions
from admbench.models.base import ForecastModel
from admbench.scene.contract import Scene
from admbench.scene.spec import ARGOVERSE1


@dataclass
class Predictions:
    """K forecasts per actor, concatenated over all batches (A rows)."""

    seq_id: np.ndarray  # int64 [A]
    city: list[str]  # [A]
    track_id: list[str]  # [A]
    actor: np.ndarray  # int64 [A], index of the actor within its scene
    is_focal: np.ndarray  # bool [A]
    trajectories: np.ndarray  # float64 [A, K, F, 2], city frame, by descending probability
    probabilities: np.ndarray | None  # float64 [A, K] as the model gave them (None: no ranking)
    ground_truth: np.ndarray | None  # float64 [A, F, 2], clean city-frame future (None: test split)
    has_ground_truth: np.ndarray  # bool [A], all F future steps observed
    # bool [A, F]: the future steps that are targets (HiVT's mask: a row exists, and the actor has a
    # row at the last observed step and two observed rows); None for the test split
    ground_truth_valid: np.ndarray | None = None
    seconds: float = 0.0  # wall time spent inside model.predict
    dataset: str = ARGOVERSE1.name  # the scenes' dataset: picks the metrics (admbench.evaluation.score)
    scenario_id: list[str] | None = None  # [A], AV2's scenario UUIDs (None for AV1 scenes)

    @property
    def num_actors(self) -> int:
        return int(self.seq_id.shape[0])

    def require_finite(self, model: str, where: str | Path | None = None) -> None:
        """Refuse forecasts or probabilities that hold a NaN or an infinity (a diverged checkpoint, or a
        scene it cannot handle), naming the first scene and track, instead of scoring them as NaN."""
        for what, arr in (("trajectory", self.trajectories), ("probability", self.probabilities)):
            if arr is None:
                continue
            bad = ~np.isfinite(arr.reshape(arr.shape[0], -1)).all(axis=1)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise AdmbenchError(f"model {model} forecast a non-finite {what} for scene {int(self.seq_id[i])} "
                                    f"(track {self.track_id[i]}; {int(bad.sum())} of {bad.size} actors): its "
                                    "weights or that scene are broken", where)


def noisy_scenes(scenes: Sequence[Scene], std: float, rng: np.random.Generator, city_map: Any) -> list[Scene]:
    """The converter's path: RawScene -> N(0, std²) on the observed steps -> HiVT framing again.

    ``city_map`` is an HD map container (Argoverse 1: both cities) or, for Argoverse 2 scenes, which
    carry a map each, anything with ``for_scene(scene)`` (:class:`admbench.datasets.argoverse2.maps.ScenarioMaps`)."""
    from admbench.scene.frames import build_scene, perturb_history, raw_from_scene

    def map_of(s: Scene) -> Any:
        return city_map.for_scene(s) if hasattr(city_map, "for_scene") else city_map

    return [build_scene(perturb_history(raw_from_scene(s), std, rng), map_of(s), s.split) for s in scenes]


def _chunks(scenes: Iterable[Scene], size: int) -> Iterator[list[Scene]]:
    chunk: list[Scene] = []
    for scene in scenes:
        chunk.append(scene)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def predict(
    model: ForecastModel,
    scenes: Iterable[Scene],
    opts: PredictOptions,
    city_map: Any = None,
    progress: Callable[[int], None] | None = None,
) -> Predictions:
    """Forecasts for the selected actors of every scene, in the city frame (see module docstring)."""
    opts.check()
    if opts.noise_std > 0 and city_map is None:
        raise AdmbenchError("--noise-std needs the HD map (--maps): noisy scenes are framed again")
    device = torch.device(resolve_device(opts.device))
    model.eval().to(device)
    gen = torch.Generator(device=device)
    gen.manual_seed(opts.seed)
    rng = np.random.default_rng(opts.seed)
    sampling = opts.sampling
    parts: dict[str, list] = {k: [] for k in ("seq", "city", "track", "actor", "focal", "traj", "prob", "gt", "has",
                                              "scenario", "dataset", "gt_valid")}
    seconds = 0.0
    if opts.max_scenes is not None:
        scenes = itertools.islice(scenes, opts.max_scenes)
    for chunk in _chunks(scenes, opts.batch_size):
        inputs = noisy_scenes(chunk, opts.noise_std, rng, city_map) if opts.noise_std > 0 else chunk
        batch = collate(inputs).to(device)
        idx = select_actors(batch, opts.agents)
        if idx.numel() == 0:
            continue
        sync(device)
        t0 = time.perf_counter()
        fc = forecast_batch(model, batch, idx, sampling, gen, frame="city")
        sync(device)
        seconds += time.perf_counter() - t0
        _collect(parts, chunk, batch, fc)
        count_scenes(len(chunk))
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
        ground_truth_valid=np.concatenate(parts["gt_valid"]) if has_gt else None,
        seconds=seconds,
        dataset=_one_dataset(parts["dataset"]),
        scenario_id=None if any(s is None for s in parts["scenario"]) else [s for part in parts["scenario"] for s in part],
    )


def _one_dataset(names: list[str]) -> str:
    """The dataset every predicted scene belongs to (one run never mixes them)."""
    found = sorted(set(names))
    if len(found) != 1:
        raise AdmbenchError(f"the scenes belong to several datasets ({', '.join(found)}): predict one at a time")
    return found[0]


def _collect(parts: dict[str, list], clean: Sequence[Scene], batch: Batch, fc: BatchForecast) -> None:
    idx = fc.actor_index.cpu().numpy()
    ptr = batch.actor_ptr.cpu().numpy()
    scene_of = batch.actor_scene.cpu().numpy()[idx]
    local = idx - ptr[scene_of]
    agent = batch.agent_index.cpu().numpy()
    parts["seq"].append(batch.seq_id.cpu().numpy()[scene_of])
    parts["city"].append(np.asarray(batch.city)[scene_of].tolist())
    parts["track"].append(np.concatenate([np.asarray(s.track_ids, dtype=object) for s in clean])[idx].tolist())
    parts["actor"].append(local.astype(np.int64))
    parts["focal"].append(idx == agent[scene_of])
    parts["traj"].append(fc.trajectories)
    parts["prob"].append(fc.probabilities)
    parts["dataset"].append(batch.dataset)
    ids = [s.scenario_id for s in clean]
    parts["scenario"].append(None if any(i is None for i in ids) else np.asarray(ids, dtype=object)[scene_of].tolist())
    spec = clean[0].spec
    hist, steps = spec.num_history, spec.num_steps
    if all(len(s.timestamps) >= steps for s in clean):
        pos = np.concatenate([s.city_positions[:, hist:steps] for s in clean])  # clean, raw
        val = np.concatenate([s.valid[:, hist:steps] for s in clean])
        target = np.concatenate([~s.padding_mask[:, hist:steps] for s in clean])
        parts["gt"].append(pos[idx].astype(np.float64))
        parts["has"].append(val[idx].all(axis=1) & target[idx].all(axis=1))
        parts["gt_valid"].append(target[idx])
    else:
        parts["gt"].append(None)
        parts["has"].append(np.zeros(len(idx), dtype=bool))
        parts["gt_valid"].append(None)


def predict_agent(model: ForecastModel, scene: Scene, opts: PredictOptions) -> tuple[np.ndarray, np.ndarray]:
    """One scene's AGENT: ``(K forecasts [K,F,2] in the scene frame by descending probability,
    probabilities [K] summing to 1)``; uniform probabilities for a model that does not rank."""
    opts.check()
    device = torch.device(resolve_device(opts.device))
    model.eval().to(device)
    batch = collate([scene]).to(device)
    gen = torch.Generator(device=device)
    gen.manual_seed(opts.seed)
    fc = forecast_batch(model, batch, batch.agent_index, opts.sampling, gen, frame="scene")
    traj = fc.trajectories[0]
    k = traj.shape[0]
    probs = np.full(k, 1.0 / k) if fc.probabilities is None else fc.probabilities[0]
    return traj, probs / probs.sum()
