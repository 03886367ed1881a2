"""AdamW with HiVT's weight-decay split, and a per-step cosine learning-rate schedule.

HiVT (``models/hivt.py: configure_optimizers``) decays only the weights of Linear, attention,
recurrent and convolution layers; biases, LayerNorm/BatchNorm/Embedding weights and free
``nn.Parameter`` tokens are exempt.  Here a parameter is judged by the module that directly owns
it, so a custom module's raw parameter is simply exempt instead of tripping an assertion.

Two schedules, both cosine from ``lr`` to 0 (``TrainConfig.lr_schedule``):

- ``cosine-step`` (default): over the run's planned optimiser steps (``epochs * steps_per_epoch``),
  updated every step; it follows HiVT's curve without the staircase and gives a meaningful
  schedule to runs shorter than an epoch;
- ``cosine-epoch``: HiVT's own, ``CosineAnnealingLR(T_max=epochs, eta_min=0)`` stepped once per
  epoch, so every step of epoch e runs at ``lr * (1 + cos(pi * e / epochs)) / 2`` (epoch 0 at ``lr``).

``--max-steps`` does not shorten either schedule: it stops a run early (as a kill would), so a
resumed run sees the same learning rates.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from torch import nn
from torch.nn.modules.conv import _ConvNd
from torch.nn.modules.rnn import RNNBase, RNNCellBase

from admbench.training.config import LR_SCHEDULES

DECAYED_MODULES: tuple[type[nn.Module], ...] = (nn.Linear, nn.MultiheadAttention, RNNBase, RNNCellBase, _ConvNd)


def parameter_groups(model: nn.Module, trainable: Iterable[nn.Parameter], weight_decay: float) -> list[dict]:
    """Two AdamW groups over ``trainable``: decayed layer weights, and everything else (wd 0).

    Order follows ``model.named_parameters`` so the optimiser state is laid out the same way in
    every run (which resume relies on)."""
    wanted = {id(p) for p in trainable}
    decay: list[nn.Parameter] = []
    no_decay: list[nn.Parameter] = []
    seen: set[int] = set()
    for module in model.modules():
        for name, param in module.named_parameters(recurse=False):
            if id(param) not in wanted or id(param) in seen:
                continue
            seen.add(id(param))
            if isinstance(module, DECAYED_MODULES) and "weight" in name:
                decay.append(param)
            else:
                no_decay.append(param)
    missing = wanted - seen
    if missing:
        raise ValueError(f"{len(missing)} trainable parameter(s) are not parameters of the model")
    groups = [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    return [g for g in groups if g["params"]]


def build_optimizer(
    model: nn.Module, trainable: Iterable[nn.Parameter], lr: float, weight_decay: float
) -> torch.optim.AdamW:
    return torch.optim.AdamW(parameter_groups(model, trainable, weight_decay), lr=lr, weight_decay=weight_decay)


class CosineDecay:
    """LR multiplier 0.5 * (1 + cos(pi * step / total)), 0 from ``total`` on (a callable object,
    so LambdaLR's state_dict stores its plain ``__dict__``)."""

    def __init__(self, total_steps: int) -> None:
        self.total_steps = max(int(total_steps), 1)

    def __call__(self, step: int) -> float:
        return 0.5 * (1.0 + math.cos(math.pi * min(step, self.total_steps) / self.total_steps))


class EpochCosineDecay:
    """LR multiplier of HiVT's per-epoch ``CosineAnnealingLR``: 0.5 * (1 + cos(pi * e / epochs)) with
    e = step // steps_per_epoch the epoch the step belongs to (constant within an epoch)."""

    def __init__(self, epochs: int, steps_per_epoch: int) -> None:
        self.epochs = max(int(epochs), 1)
        self.steps_per_epoch = max(int(steps_per_epoch), 1)

    def __call__(self, step: int) -> float:
        epoch = min(step // self.steps_per_epoch, self.epochs)
        return 0.5 * (1.0 + math.cos(math.pi * epoch / self.epochs))


def cosine_schedule(optimizer: torch.optim.Optimizer, total_steps: int, steps_per_epoch: int | None = None,
                    kind: str = "cosine-step") -> torch.optim.lr_scheduler.LambdaLR:
    """The run's LambdaLR (stepped after every optimiser step) for ``kind`` in :data:`LR_SCHEDULES`."""
    if kind == "cosine-step":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, CosineDecay(total_steps))
    if kind == "cosine-epoch":
        spe = max(int(steps_per_epoch or total_steps), 1)
        return torch.optim.lr_scheduler.LambdaLR(optimizer, EpochCosineDecay(max(total_steps // spe, 1), spe))
    raise ValueError(f"unknown learning-rate schedule {kind!r} (known: {', '.join(LR_SCHEDULES)})")
