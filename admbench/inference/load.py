"""The model that will forecast: a checkpoint, or a zoo baseline that needs no training, checked
against the shards it will read."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from admbench.errors import AdmbenchError
from admbench.models.base import ForecastModel
from admbench.scene.contract import RADIUS

BASELINES = ("cv", "constant-velocity")  # names accepted in place of a checkpoint path


def check_fits_shards(model: ForecastModel, shards: str | Path) -> None:
    """Refuse a model whose lane radius differs from the one its shards were converted with.

    The converter keeps only lane segments (and lane-actor pairs) within the shards' radius, so a
    model configured with a larger radius would silently see lanes cut at the shards' one, and a
    model trained on other shards would meet a context it never saw. History and horizon lengths
    are the scene contract's for shards and models alike, so the radius is what can differ."""
    from admbench.shards.manifest import read_json

    want = getattr(getattr(model, "config", None), "radius", None)
    manifest = Path(shards) / "manifest.json"
    if want is None or not manifest.is_file():
        return
    doc = read_json(manifest)
    options = doc.get("options") if isinstance(doc, dict) else None
    built = options.get("radius", RADIUS) if isinstance(options, dict) else RADIUS
    if float(built) != float(want):
        raise AdmbenchError(
            f"model {getattr(model, 'name', type(model).__name__)!r} uses a lane radius of {float(want):g} m but "
            f"these shards were converted with radius {float(built):g} m; convert with the model's radius or "
            "configure the model with the shards'", manifest)


def load_model_or_baseline(checkpoint: str | Path, device: str, shards: str | Path | None = None
                           ) -> tuple[ForecastModel, dict[str, Any]]:
    """A checkpoint path, or the name of a zoo model that needs no training (``cv``): ``(model in
    eval mode on device, checkpoint metadata)``; with ``shards``, refused unless it fits them
    (:func:`check_fits_shards`)."""
    from admbench.models.checkpoint import build_model_from_dict, load_model

    spec = str(checkpoint)
    if not Path(spec).exists() and spec in BASELINES:
        model = build_model_from_dict(spec, {})
        model.to(device).eval()
        meta: dict[str, Any] = {"model_name": model.name, "stage": 0, "checkpoint": None}
    else:
        model, meta = load_model(spec, device=device)
    if shards is not None:
        check_fits_shards(model, shards)
    return model, meta
