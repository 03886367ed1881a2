"""Inference: the only room where a model meets framed scenes.

Evaluation, the tables, the renderer, the submission writer, training validation and the
benchmarks all forecast through here, so sampler options, frames and mode order are decided once:

- :mod:`.options`: :class:`SamplerOptions` (K, sampler, steps) and :class:`PredictOptions`;
- :mod:`.forecast`: one batch through ``model.predict`` into the scene or city frame;
- :mod:`.predict`: many scenes (with optional history noise) into :class:`Predictions`;
- :mod:`.timing`: latency of the same call;
- :mod:`.load`: a checkpoint or a baseline by name.
"""

from admbench.inference.forecast import BatchForecast, forecast_batch, scene_frame_truth, select_actors
from admbench.inference.load import load_model_or_baseline
from admbench.inference.options import AGENT_MODES, SAMPLERS, PredictOptions, SamplerOptions
from admbench.inference.predict import Predictions, noisy_scenes, predict, predict_agent
from admbench.inference.timing import time_calls, time_predict

__all__ = [
    "AGENT_MODES", "SAMPLERS", "BatchForecast", "PredictOptions", "Predictions", "SamplerOptions",
    "forecast_batch", "load_model_or_baseline", "noisy_scenes", "predict", "predict_agent", "scene_frame_truth",
    "select_actors", "time_calls", "time_predict",
]
