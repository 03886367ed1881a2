"""The training step as :mod:`admbench.training.loop` runs it, timed: what ``bench train`` reports and
what a pipeline's budget is planned from (:mod:`admbench.pipeline.budget`).

A step is: fetch the next batch from :class:`~admbench.data.reader.SceneLoader` (shuffled, the
shard decode cached as in training), move it to the device, ``losses(batch, stage)``, backward,
AdamW with HiVT's weight-decay split. :func:`step_rig` builds what the step needs once;
:func:`time_steps` times steps on it; :func:`measure` is the two together.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch


@dataclass
class StepRig:
    """A seeded model in one stage, its optimiser and an endless shuffled stream of batches."""

    model_name: str
    hidden: int
    stage: int
    batch_size: int
    model: Any
    params: list[torch.nn.Parameter]
    opt: torch.optim.Optimizer
    batches: Iterator[Any]
    device: torch.device


def step_rig(shards: Path, model_name: str, hidden: int, *, stage: int = 1, batch_size: int = 32,
             split: str = "train", device: str = "cpu", seed: int = 0,
             model_config: dict[str, Any] | None = None) -> StepRig:
    """The model ``model_name`` at ``hidden`` (``model_config``: further zoo config keys), built for
    the shards' time axis (20 / 30 steps on Argoverse 1, 50 / 60 on Argoverse 2), in ``stage``, with
    AdamW and the shuffled loader of ``split`` (reshuffled per pass, without end)."""
    from admbench.core.device import resolve_device
    from admbench.core.memory import retain_freed_memory
    from admbench.errors import AdmbenchError
    from admbench.inference.load import shard_lengths
    from admbench.models.checkpoint import build_model_from_dict
    from admbench.training.loop import open_loader
    from admbench.training.optim import build_optimizer

    dev = torch.device(resolve_device(device))
    retain_freed_memory()  # as the training loop does
    torch.manual_seed(seed)
    model = build_model_from_dict(model_name, {**shard_lengths(shards), **(model_config or {}), "hidden": hidden})
    if stage not in model.stages:
        raise AdmbenchError(f"model {model_name!r} has no stage {stage}")
    params = model.configure_stage(stage)
    model.to(dev).train()
    opt = build_optimizer(model, params, lr=5e-4, weight_decay=1e-4)
    loader = open_loader(shards, split, batch_size, shuffle=True, seed=seed, rank=0, world_size=1, drop_last=False)
    if len(loader) < 1:
        raise AdmbenchError(f"no batches in split {split!r}", shards)

    def batches() -> Iterator[Any]:
        epoch = 0
        while True:
            loader.set_epoch(epoch)
            yield from loader
            epoch += 1

    return StepRig(model_name, hidden, stage, batch_size, model, params, opt, batches(), dev)


def time_steps(rig: StepRig, steps: int = 10, warmup: int = 2, bf16: bool = False) -> tuple[dict[str, Any], Any]:
    """Time ``steps`` training steps after ``warmup`` untimed ones (``bf16``: the loss under bfloat16
    autocast, as ``train --bf16`` runs it). Returns (the row ``bench train`` prints, the last batch)."""
    dev = rig.device

    def sync() -> None:
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    data_s = total_s = 0.0
    scenes = 0
    batch = None
    for i in range(warmup + steps):
        sync()
        t0 = time.perf_counter()
        batch = next(rig.batches).to(dev)
        sync()
        t1 = time.perf_counter()
        with torch.autocast(device_type=dev.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext():
            loss = rig.model.losses(batch, rig.stage)["loss"]
        rig.opt.zero_grad(set_to_none=True)
        loss.backward()
        rig.opt.step()
        sync()
        t2 = time.perf_counter()
        if i >= warmup:
            data_s += t1 - t0
            total_s += t2 - t0
            scenes += batch.num_scenes
    row = {"model": rig.model_name, "hidden": rig.hidden, "stage": rig.stage, "batch_size": rig.batch_size,
           "steps": steps, "scenes": scenes, "scenes_per_s": scenes / total_s,
           "ms_per_step": 1000.0 * total_s / steps, "data_share": data_s / total_s,
           "parameters": sum(p.numel() for p in rig.params)}
    return row, batch


def measure(shards: Path, model_name: str, hidden: int, *, stage: int = 1, steps: int = 10, warmup: int = 2,
            batch_size: int = 32, split: str = "train", device: str = "cpu", seed: int = 0,
            model_config: dict[str, Any] | None = None, bf16: bool = False) -> dict[str, Any]:
    """Time ``steps`` training steps of ``model_name`` at ``hidden`` after ``warmup`` untimed ones
    (:func:`step_rig`, then :func:`time_steps`)."""
    rig = step_rig(shards, model_name, hidden, stage=stage, batch_size=batch_size, split=split, device=device,
                   seed=seed, model_config=model_config)
    return time_steps(rig, steps, warmup, bf16)[0]
