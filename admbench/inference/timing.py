"""Latency of forecasting: what the inference-time table and ``admbench bench inference`` time.

Both time the same call as evaluation makes (:func:`admbench.inference.forecast.sample`, encoder
included, focal AGENT, batch of one scene already on the device), with CUDA synchronised around
each call so the wall clock measures the work and not its launch.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from admbench.data.batch import collate
from admbench.inference.forecast import sample, sync
from admbench.inference.options import SamplerOptions
from admbench.models.base import ForecastModel
from admbench.scene.contract import Scene


def time_calls(fn: Callable[[int], object], count: int, device: torch.device, warmup: int = 0) -> np.ndarray:
    """Milliseconds of ``fn(i)`` for ``i`` in ``range(count)``, after ``warmup`` untimed calls
    ``fn(0), fn(1), ...`` (indices wrap modulo ``count``)."""
    for i in range(warmup):
        fn(i % count)
    ms = np.empty(count)
    for i in range(count):
        sync(device)
        t0 = time.perf_counter()
        fn(i)
        sync(device)
        ms[i] = (time.perf_counter() - t0) * 1e3
    return ms


def time_predict(model: ForecastModel, scenes: Sequence[Scene], device: str, sampling: SamplerOptions | None = None,
                 warmup: int = 3, seed: int = 2022) -> np.ndarray:
    """Milliseconds of forecasting each scene's AGENT, one scene per call (batch 1, already on the
    device, encoder included), after ``warmup`` untimed calls over the first scenes."""
    sampling = sampling or SamplerOptions()
    dev = torch.device(device)
    model.eval().to(dev)
    gen = torch.Generator(device=dev)
    gen.manual_seed(seed)
    batches = [collate([s]).to(dev) for s in scenes]
    if not batches:
        return np.zeros(0)

    def call(i: int) -> None:
        sample(model, batches[i], batches[i].agent_index, sampling, gen)

    return time_calls(call, len(batches), dev, warmup=warmup)
