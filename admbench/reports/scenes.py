"""The scenes and models a table runs on: loaded once, shared by every row of the table."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

from admbench.errors import AdmbenchError
from admbench.evaluation.evaluate import evaluate
from admbench.inference.load import load_model_or_baseline
from admbench.inference.options import PredictOptions
from admbench.models.base import ForecastModel
from admbench.scene.contract import Scene
from admbench.shards.shardset import ShardSet


def load_eval_scenes(shards: str | Path, split: str, max_scenes: int | None) -> list[Scene]:
    """The first ``max_scenes`` scenes of ``shards/<split>`` in manifest order (all when None)."""
    scenes = list(itertools.islice(ShardSet.open(shards).iter_scenes(split), max_scenes))
    if not scenes:
        raise AdmbenchError(f"no scenes in split {split!r}", shards)
    if any(s.y is None for s in scenes):
        raise AdmbenchError(f"split {split!r} has no futures: tables need train/val/sample scenes", shards)
    return scenes


def run_metrics(model: ForecastModel, scenes: list[Scene], *, k: int = 6, sampler: str | None = None,
                steps: int | None = None, device: str = "cpu", batch_size: int = 32, seed: int = 2022,
                noise_std: float = 0.0, city_map: Any = None) -> dict[str, float]:
    """Official metrics at K (top-K by probability) for the focal AGENTs of ``scenes``."""
    opts = PredictOptions(k=k, sampler=sampler, steps=steps, device=device, batch_size=batch_size, seed=seed,
                         noise_std=noise_std)
    result = evaluate(model, scenes, opts, city_map=city_map, ks=(k,))
    return result.summary["metrics"][f"K={k}"]


def load(checkpoint: str | Path, device: str, shards: str | Path | None = None) -> tuple[ForecastModel, dict[str, Any]]:
    """A table's model (checkpoint or ``cv``), refused unless it fits ``shards`` (see inference.load)."""
    return load_model_or_baseline(checkpoint, device, shards=shards)
