"""The model that will forecast: a checkpoint, or a zoo baseline that needs no training."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from admbench.models.base import ForecastModel

BASELINES = ("cv", "constant-velocity")  # names accepted in place of a checkpoint path


def load_model_or_baseline(checkpoint: str | Path, device: str) -> tuple[ForecastModel, dict[str, Any]]:
    """A checkpoint path, or the name of a zoo model that needs no training (``cv``): ``(model in
    eval mode on device, checkpoint metadata)``."""
    from admbench.models.checkpoint import build_model_from_dict, load_model

    spec = str(checkpoint)
    if not Path(spec).exists() and spec in BASELINES:
        model = build_model_from_dict(spec, {})
        model.to(device).eval()
        return model, {"model_name": model.name, "stage": 0, "checkpoint": None}
    return load_model(spec, device=device)
