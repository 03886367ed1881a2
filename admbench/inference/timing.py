"""Latency of forecasting: what the inference-time table and ``admbench bench inference`` time.

Both time the same call as evaluation makes (:func:`admbench.inference.forecast.sample`, encoder
included, focal AGENT, batch of one scene already on the device), with CUDA synchronised around
each call so the wall clock measures the work and not its launch.

A table compares its rows' latencies, so :func:`time_predict_interleaved` times them round-robin
(scene 0 of every row, then scene 1 of every row, ...): a change of machine load while the table
runs then hits every row alike. Timed one row after another, the demo's own table once showed
ADM-5 at 80 ms against DDIM-5's 53 ms on an idle VM, when the same two calls interleaved take the
same time (ADM-5 runs the same five denoiser calls plus a small estimator).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np
import torch

from admbench.core.seeds import DEFAULT_SEED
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
                 warmup: int = 3, seed: int = DEFAULT_SEED) -> np.ndarray:
    """Milliseconds of forecasting each scene's AGENT, one scene per call (batch 1, already on the
    device, encoder included), after ``warmup`` untimed calls over the first scenes."""
    return time_predict_interleaved([(model, sampling or SamplerOptions(), len(scenes))], scenes, device,
                                    warmup=warmup, seed=seed)[0]


def time_predict_interleaved(runs: Sequence[tuple[ForecastModel, SamplerOptions, int]], scenes: Sequence[Scene],
                             device: str, warmup: int = 3, seed: int = DEFAULT_SEED) -> list[np.ndarray]:
    """Milliseconds per scene of each run ``(model, sampling, n)`` on its first ``n`` of ``scenes``
    (batch 1, AGENT, encoder included, as :func:`time_predict`), the runs' calls interleaved: every
    run makes ``warmup`` untimed calls (over its first scenes, wrapping), then scene ``i`` is timed
    for every run before scene ``i + 1`` for any. Each run draws from its own generator seeded with
    ``seed``, as if timed alone."""
    dev = torch.device(device)
    batches = [collate([s]).to(dev) for s in scenes]
    plans = []
    for model, sampling, n in runs:
        model.eval().to(dev)
        gen = torch.Generator(device=dev)
        gen.manual_seed(seed)
        plans.append((model, sampling, min(int(n), len(batches)), gen))

    def call(plan: tuple[ForecastModel, SamplerOptions, int, torch.Generator], i: int) -> float:
        model, sampling, _, gen = plan
        sync(dev)
        t0 = time.perf_counter()
        sample(model, batches[i], batches[i].agent_index, sampling, gen)
        sync(dev)
        return (time.perf_counter() - t0) * 1e3

    for w in range(warmup):
        for plan in plans:
            if plan[2]:
                call(plan, w % plan[2])
    ms: list[list[float]] = [[] for _ in plans]
    for i in range(max((p[2] for p in plans), default=0)):
        for j, plan in enumerate(plans):
            if i < plan[2]:
                ms[j].append(call(plan, i))
    return [np.asarray(m, dtype=float) for m in ms]
