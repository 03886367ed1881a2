"""The model that will forecast: a checkpoint, or a zoo baseline that needs no training, checked
against the shards it will read."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from admbench.models.base import ForecastModel
from admbench.shards.shardset import ShardSet

BASELINES = ("cv", "constant-velocity")  # names accepted in place of a checkpoint path


def check_fits_shards(model: ForecastModel, shards: str | Path | ShardSet, where: str | Path | None = None) -> None:
    """Refuse a model whose lane radius (or history / horizon length) differs from the shards'.

    The converter keeps only lane segments (and lane-actor pairs) within the shards' radius, so a
    model configured with a larger radius would silently see lanes cut at the shards' one, and a
    model trained on other shards would meet a context it never saw. The comparison is
    :meth:`admbench.shards.shardset.ShardSet.check_model`'s (which opens the folder strictly);
    ``where`` (the checkpoint) starts the message."""
    ShardSet.open(shards).check_model(model, where)


def shard_lengths(shards: str | Path | ShardSet) -> dict[str, int]:
    """``{"num_history": H, "num_future": F}`` of the shards (20 / 30 Argoverse 1, 50 / 60 Argoverse 2):
    the model config keys a model built for these shards takes from them."""
    o = ShardSet.open(shards).options
    return {"num_history": int(o.num_history), "num_future": int(o.num_future)}


def load_model_or_baseline(checkpoint: str | Path, device: str, shards: str | Path | ShardSet | None = None
                           ) -> tuple[ForecastModel, dict[str, Any]]:
    """A checkpoint path, or the name of a zoo model that needs no training (``cv``): ``(model in
    eval mode on device, checkpoint metadata)``; with ``shards``, refused unless it fits them
    (:func:`check_fits_shards`)."""
    from admbench.models.checkpoint import build_model_from_dict, load_model

    spec = str(checkpoint)
    if not Path(spec).exists() and spec in BASELINES:
        # a baseline has nothing trained: it takes the history / horizon of the shards it will read
        model = build_model_from_dict(spec, {} if shards is None else shard_lengths(shards))
        model.to(device).eval()
        meta: dict[str, Any] = {"model_name": model.name, "stage": 0, "checkpoint": None}
    else:
        model, meta = load_model(spec, device=device)
    if shards is not None:
        check_fits_shards(model, shards, spec)
    return model, meta
