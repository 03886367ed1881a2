"""Zoo models at test size: the paper's architecture with narrow widths and few layers.

``small_config(name)`` takes the test sizes that the model's config dataclass has, so a model
added to the zoo with a config built on the same fields (EncoderConfig / DiffusionConfig) is
test-sized without an entry here.
"""

from __future__ import annotations

import dataclasses

from admbench.models.base import ForecastModel
from admbench.models.zoo import build_model, default_config

SMALL = {"hidden": 16, "num_heads": 2, "num_temporal_layers": 1, "num_global_layers": 1}
SMALL_DIFF = {**SMALL, "denoiser_layers": 1, "denoiser_heads": 2, "estimator_enc_width": 16,
              "estimator_dec_width": 32, "mlp_estimator_width": 32, "diffusion_steps": 100}


def small_config(name: str) -> dict[str, object]:
    """The test-size overrides of zoo model ``name`` (those of SMALL_DIFF its config has)."""
    fields = {f.name for f in dataclasses.fields(default_config(name))}
    return {k: v for k, v in SMALL_DIFF.items() if k in fields}


def small(name: str) -> ForecastModel:
    """Zoo model ``name`` at test size (``cv`` has no size)."""
    return build_model(name, small_config(name))
