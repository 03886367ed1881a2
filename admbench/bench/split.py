"""One ADM forecast taken apart: encoder, estimator, denoising steps, heads, each timed alone.

``bench inference`` prints this split beside the samplers' latency. The module imports nothing of
admbench and calls only the model interface every version has (``encode``, ``estimator``,
``sampler``/``run``, ``heads``), so the developers' side-by-side timing (``benchmarks/``) loads this
one file by path into a worker running another checkout, and both sides are split by the same code.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch


def adm_parts(model: Any, batch: Any, k: int, generator: torch.Generator | None) -> list[tuple[str, Callable[[], Any]]]:
    """One ADM forecast of the batch's AGENTs as its parts, (name, call) in the order they run:
    encoder with the aggregator, estimator, the gamma denoising steps, heads. Each call leaves what
    the next one reads, so they are run in this order (under ``torch.inference_mode``)."""
    held: dict[str, Any] = {}
    smp = model.sampler("adm")

    def encoder() -> None:
        held["local"], held["glob"], held["phi"] = model.encode(batch, batch.agent_index)

    def estimator() -> None:
        held["start"] = model.prior(batch, batch.agent_index, held["phi"])

    def denoiser() -> None:
        held["traj"] = model.run(smp, held["phi"], k, start=held["start"], generator=generator)

    def heads() -> None:
        feats = model.heads.features(held["local"], held["glob"])
        ranks_trajectories = getattr(model.config, "ranking", "actor") == "trajectory"
        (model.heads.logits(feats, held["traj"]) if ranks_trajectories else model.heads.logits(feats)).softmax(-1)

    return [("encoder", encoder), ("estimator", estimator), ("denoiser steps", denoiser), ("heads", heads)]


def component_split(model: Any, batch: Any, k: int, generator: torch.Generator | None,
                    warmup: int = 2) -> dict[str, float]:
    """Wall ms of each part of one ADM forecast (:func:`adm_parts`), after ``warmup`` untimed passes."""
    out: dict[str, float] = {}
    parts = adm_parts(model, batch, k, generator)
    with torch.inference_mode():
        for _ in range(warmup + 1):
            for name, call in parts:
                t0 = time.perf_counter()
                call()
                out[name] = (time.perf_counter() - t0) * 1000.0
    return out
