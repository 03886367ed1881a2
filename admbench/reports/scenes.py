"""The scenes and models a table runs on: loaded once, shared by every row of the table."""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from admbench.core.seeds import DEFAULT_SEED
from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.evaluation.evaluate import evaluate
from admbench.inference.load import load_model_or_baseline
from admbench.inference.options import PredictOptions
from admbench.metrics import by_dataset
from admbench.metrics.by_dataset import definitions_note
from admbench.models.base import ForecastModel
from admbench.scene.contract import Scene
from admbench.shards.shardset import ShardSet

# Up to this many scenes a table holds them in memory (~140 KB each decoded: ~290 MB); more are streamed
# from the shards for every row, so the whole val split (39,472 scenes, ~5.5 GB decoded) never is.
IN_MEMORY_SCENES = 2048


class StreamedScenes(Sequence[Scene]):
    """The first ``count`` scenes of ``shards/<split>``, read again from the shards on every pass.

    Enough of a sequence for the tables: ``len``, iteration, and prefixes (``scenes[:n]``, itself
    streamed, or a list when short); any other index reads up to it."""

    def __init__(self, shards: str | Path, split: str, count: int) -> None:
        self.shards, self.split, self.count = shards, split, count

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[Scene]:
        return itertools.islice(ShardSet.open(self.shards).iter_scenes(self.split), self.count)

    def __getitem__(self, index):  # noqa: ANN001, ANN204 - int or slice, as Sequence
        if isinstance(index, slice) and index.start in (None, 0) and index.step in (None, 1):
            n = min(self.count, self.count if index.stop is None else max(index.stop, 0))
            return list(itertools.islice(self, n)) if n <= IN_MEMORY_SCENES else StreamedScenes(
                self.shards, self.split, n)
        if isinstance(index, slice):
            return list(self)[index]
        i = index + self.count if index < 0 else index
        if not 0 <= i < self.count:
            raise IndexError(index)
        return next(itertools.islice(self, i, None))


def load_eval_scenes(shards: str | Path, split: str, max_scenes: int | None) -> Sequence[Scene]:
    """The first ``max_scenes`` scenes of ``shards/<split>`` in manifest order (all when None): a list
    up to :data:`IN_MEMORY_SCENES`, else a :class:`StreamedScenes` (memory stays one shard's worth)."""
    shard_set = ShardSet.open(shards)
    total = shard_set.num_scenes(split)
    n = total if max_scenes is None else min(max_scenes, total)
    if n > IN_MEMORY_SCENES:
        first = next(iter(shard_set.iter_scenes(split)), None)
        if first is not None and first.y is None:
            raise AdmbenchError(f"split {split!r} has no futures: tables need train/val/sample scenes", shards)
        return StreamedScenes(shards, split, n)
    scenes = list(itertools.islice(shard_set.iter_scenes(split), max_scenes))
    if not scenes:
        raise AdmbenchError(f"no scenes in split {split!r}", shards)
    if any(s.y is None for s in scenes):
        raise AdmbenchError(f"split {split!r} has no futures: tables need train/val/sample scenes", shards)
    return scenes


def dataset_notes(scenes: Sequence[Scene]) -> list[str]:
    """The note a table on other than Argoverse 1 scenes carries: whose definitions its numbers follow
    (an AV1 table's notes are as they always were)."""
    spec = scenes[0].spec
    if get_dataset(spec.name).reference_metrics:
        return []
    notes = [f"{spec.name}: {spec.num_history} observed / {spec.num_future} future steps at {spec.hz:g} Hz; "
             + definitions_note(spec.name)]
    if by_dataset.masks_gaps(spec.name):  # the smallest ADE of the K, taken apart from the min-FDE one
        notes.append("minADE can exceed minFDE here: the two are minima over the K forecasts taken separately, "
                     "and K spread-out forecasts bring an end point close to the truth more easily than a whole "
                     f"path (minADE averages all {spec.num_future} steps; the ADE of the min-FDE forecast, "
                     "minADE@FDE, is never below minADE).")
    return notes


def run_metrics(model: ForecastModel, scenes: Sequence[Scene], *, k: int = 6, sampler: str | None = None,
                steps: int | None = None, device: str = "cpu", batch_size: int = 32, seed: int = DEFAULT_SEED,
                noise_std: float = 0.0, city_map: Any = None, source: str | Path | None = None) -> dict[str, float]:
    """Official metrics at K (top-K by probability) for the focal AGENTs of ``scenes``, with
    ``minFDE@1`` (the most probable forecast alone: how well the model ranks its modes) and the
    forecasts' ``diversity_m``, ``smooth_m`` and the ground truth's ``smooth_gt_m``
    (:mod:`admbench.evaluation.forecast_stats`); a non-finite forecast or metric is refused, naming
    ``source`` (the model's checkpoint)."""
    opts = PredictOptions(k=k, sampler=sampler, steps=steps, device=device, batch_size=batch_size, seed=seed,
                         noise_std=noise_std)
    result = evaluate(model, scenes, opts, city_map=city_map, ks=tuple(sorted({1, k})), source=source)
    return summary_row(result.summary, k)


def summary_row(summary: dict[str, Any], k: int) -> dict[str, Any]:
    """One table row's numbers from an evaluation summary scored at K=1 and K=k."""
    return {**summary["metrics"][f"K={k}"], "minFDE@1": summary["metrics"]["K=1"]["minFDE"],
            **summary["forecasts"]}


def load(checkpoint: str | Path, device: str, shards: str | Path | None = None) -> tuple[ForecastModel, dict[str, Any]]:
    """A table's model (checkpoint or ``cv``), refused unless it fits ``shards`` (see inference.load)."""
    return load_model_or_baseline(checkpoint, device, shards=shards)
