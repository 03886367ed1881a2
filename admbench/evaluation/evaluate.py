"""Run a model over a split's scenes and score its forecasts with the official metrics.

The chain is :func:`admbench.inference.predict` (scenes -> optional history noise -> batches ->
city-frame forecasts by descending probability) then :func:`admbench.evaluation.score.score`
(the official definitions of the scenes' dataset, Argoverse 1 or 2), then, for ``admbench eval --out``,
:mod:`admbench.evaluation.outputs`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from admbench.core.device import resolve_device
from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.evaluation.forecast_stats import forecast_stats
from admbench.evaluation.outputs import write_eval_outputs
from admbench.evaluation.result import EvalResult
from admbench.evaluation.score import left_out, score
from admbench.inference.load import load_model_or_baseline
from admbench.inference.options import PredictOptions
from admbench.inference.predict import predict
from admbench.models.base import ForecastModel
from admbench.scene.contract import Scene

EvalOptions = PredictOptions  # eval scores exactly what it predicted: its options are the prediction's


def evaluate(
    model: ForecastModel,
    scenes: Iterable[Scene],
    opts: PredictOptions | None = None,
    city_map: Any = None,
    ks: Sequence[int] | None = None,
    progress: Callable[[int], None] | None = None,
    source: str | Path | None = None,
    check_cover: bool = False,
) -> EvalResult:
    """Predict and score: the library form of ``admbench eval`` (``city_map``: an HDMap, needed for
    DAC and for ``noise_std > 0``; ``check_cover``: refuse a map that does not cover the scenes). A
    forecast, probability or metric that is not finite is refused (naming ``source``, the checkpoint,
    and the scene) rather than reported as NaN."""
    opts = opts or PredictOptions()
    opts = replace(opts, device=resolve_device(opts.device))  # the summary records the device used
    pred = predict(model, scenes, opts, city_map=city_map, progress=progress)
    name = getattr(model, "name", type(model).__name__)
    pred.require_finite(name, source)
    # DAC needs Argoverse 1's city maps; an AV2 map container only serves the re-framing of noisy scenes
    per_actor, metrics = score(pred, ks, city_maps=city_map if get_dataset(pred.dataset).drivable_area else None,
                               check_cover=check_cover)
    bad = [f"{m} at {k}" for k, vals in metrics.items() for m, v in vals.items() if not np.isfinite(v)]
    if bad:
        raise AdmbenchError(f"model {name}: metric(s) {', '.join(bad)} are not finite", source)
    summary: dict[str, Any] = {
        "model": name,
        "dataset": pred.dataset,
        "num_scenes": int(len(np.unique(pred.seq_id))),
        "num_actors": int(pred.num_actors),
        "num_scored": int(per_actor.height),
        "num_left_out": left_out(pred),
        "options": asdict(opts),
        "metrics": metrics,
        "forecasts": forecast_stats(pred),
        "predict_seconds": pred.seconds,
    }
    if opts.agents == "all":
        focal = per_actor.filter(per_actor["is_focal"])
        summary["metrics_focal"] = {
            key: {m: float(focal[f"{m}_K{key[2:]}"].mean()) for m in vals} for key, vals in metrics.items()
        } if focal.height else {}
    return EvalResult(pred, per_actor, summary)


def evaluate_checkpoint(
    checkpoint: str | Path,
    shards: str | Path,
    split: str = "val",
    opts: PredictOptions | None = None,
    maps: str | Path | None = None,
    out: str | Path | None = None,
    command: str | None = None,
) -> EvalResult:
    """``admbench eval``: load, run over ``shards/<split>``, score, and (with ``out``) write
    ``per_actor.parquet``, ``summary.json`` and ``summary.md`` there."""
    import contextlib

    from admbench.core.lock import output_lock

    with output_lock(out, "admbench eval") if out is not None else contextlib.nullcontext():
        return _evaluate_checkpoint(checkpoint, shards, split, opts, maps, out, command)


def _evaluate_checkpoint(checkpoint: str | Path, shards: str | Path, split: str, opts: PredictOptions | None,
                         maps: str | Path | None, out: str | Path | None, command: str | None) -> EvalResult:
    from admbench.core.progress import progress_bar
    from admbench.shards.shardset import ShardSet

    opts = opts or PredictOptions()
    opts.check()  # a bad option is reported before any file is opened
    opts = replace(opts, device=resolve_device(opts.device))  # the caller's options stay as given
    shardset = ShardSet.open(shards)
    model, meta = load_model_or_baseline(checkpoint, opts.device, shards=shardset)
    city_map = load_maps(maps, shardset.options.dataset, shardset.options.get("centerline", "json"))
    total = shardset.num_scenes(split)
    if opts.max_scenes is not None:
        total = min(total, opts.max_scenes)
    shardset.verify_files([split], max_scenes=opts.max_scenes)  # a corrupt shard is refused before the first batch
    with progress_bar(total, f"eval {split}") as bar:
        result = evaluate(model, shardset.iter_scenes(split), opts, city_map=city_map, progress=bar.update,
                          source=checkpoint, check_cover=True)
    result.summary.update(_provenance(checkpoint, meta, shards, split, maps, command, opts.device))
    if out is not None:
        write_eval_outputs(result, Path(out))
    return result


def load_maps(maps: str | Path | None, dataset: str, centerline: str = "json") -> Any:
    """The maps named by ``--maps`` for shards of ``dataset``: Argoverse 1's ``map_files`` folder (both
    cities; DAC and noise), or an Argoverse 2 raw root (each scenario's own map, with the centerlines
    the shards were converted with; noise only); None: none."""
    if maps is None:
        return None
    return get_dataset(dataset).eval_maps(Path(maps), centerline)


def _provenance(checkpoint, meta, shards, split, maps, command, device) -> dict[str, Any]:  # noqa: ANN001
    """Where the numbers came from, with every path relative to the working directory: a user commits
    ``summary.json``/``summary.md`` beside their tables, and an absolute path says nothing elsewhere."""
    from admbench.core.paths import shown_command, shown_path
    from admbench.core.provenance import machine_description, provenance

    return {
        "checkpoint": shown_path(checkpoint) if meta.get("checkpoint", True) is not None else f"{checkpoint} (no checkpoint)",
        "checkpoint_stage": meta.get("stage"),
        "checkpoint_step": meta.get("step"),
        "shards": shown_path(shards),
        "split": split,
        "maps": None if maps is None else shown_path(maps),
        "device": device,
        "machine": machine_description(),
        "command": None if command is None else shown_command(command),
        **provenance(),
    }
