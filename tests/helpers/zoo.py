"""Zoo models at test size: the paper's architecture with narrow widths and few layers."""

from __future__ import annotations

from admbench.models.base import ForecastModel
from admbench.models.zoo import build_model

SMALL = {"hidden": 16, "num_heads": 2, "num_temporal_layers": 1, "num_global_layers": 1}
SMALL_DIFF = {**SMALL, "denoiser_layers": 1, "denoiser_heads": 2, "estimator_enc_width": 16,
              "estimator_dec_width": 32, "mlp_estimator_width": 32, "diffusion_steps": 100}


def small(name: str) -> ForecastModel:
    """Zoo model ``name`` at test size (``cv`` has no size)."""
    if name == "cv":
        return build_model("cv")
    return build_model(name, SMALL if name == "hivt" else SMALL_DIFF)
