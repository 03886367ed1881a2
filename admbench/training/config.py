"""Training settings: one dataclass with HiVT/ADM defaults, read from TOML ``[train]`` and CLI flags.

A TOML file has two sections: ``[model]`` (handed to the zoo's ``config_from_dict``) and
``[train]`` (the fields of :class:`TrainConfig`).  Unknown keys are errors that name the file, so a
typo never silently trains with a default.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from admbench.core.options import option
from admbench.errors import AdmbenchError

# Fields that define the optimisation trajectory: a resumed run must keep them, or it would not
# be the run it claims to continue.
# what ``train --logger`` writes beside the JSONL record (admbench.training.tb_log for the events)
LOGGERS = ("csv", "tensorboard", "none")
LOCKED_ON_RESUME = ("epochs", "batch_size", "lr", "weight_decay", "seed", "shuffle", "train_split", "drop_last",
                    "lr_schedule")
LR_SCHEDULES = ("cosine-step", "cosine-epoch")  # admbench.training.optim.cosine_schedule (kept torch-free here)


@dataclass
class TrainConfig:
    """Everything about a training run that is not the model (defaults: HiVT's train.py / ADM)."""

    epochs: int = option(64, "Epochs")
    batch_size: int = option(32, "Scenes per batch and rank")
    lr: float = option(5e-4, "Peak AdamW learning rate, cosine to 0")
    weight_decay: float = option(1e-4, "AdamW weight decay on layer weights")
    lr_schedule: str = option("cosine-step", "cosine-step: cosine to 0 over the run's steps, updated every step; "
                              "cosine-epoch: HiVT's CosineAnnealingLR(T_max=epochs), stepped once per epoch")
    seed: int = option(2022, "Seed for init, shuffling and noise")
    device: str = option("auto", "auto, cpu or cuda[:N]")
    max_steps: int | None = option(None, "Stop (with a checkpoint) after this many optimiser steps in total")
    checkpoint_every: int = option(1000, "Steps between mid-epoch checkpoints (0: epoch ends only)")
    train_split: str = option("train", "Split to train on")
    val_split: str | None = option("val", "Split for per-epoch validation ('none': no validation, no -best "
                                   "checkpoint)")
    val_scenes: int | None = option(1000, "Validation scenes per epoch (None: the whole split)")
    val_k: int = option(6, "Forecasts per AGENT in validation", cli=False)
    val_sampler: str | None = option(None, "Validation sampler (None: the model's default)", cli=False)
    val_steps: int | None = option(None, "Validation sampler steps", cli=False)
    shuffle: bool = option(True, "Shuffle the training scenes each epoch", cli=False)
    drop_last: bool = option(False, "Drop the last incomplete batch", cli=False)
    bf16: bool = option(False, "bfloat16 autocast (meant for CUDA)")
    num_threads: int | None = option(None, "torch.set_num_threads for this run")
    deterministic: bool = option(True, "torch.use_deterministic_algorithms on CPU", cli=False)
    find_unused_parameters: bool = option(True, "DDP: tolerate trainable parameters a stage's loss skips", cli=False)
    progress: bool | None = option(None, "Progress (None: a bar on a terminal, a line every 10 s in a log)")
    logger: str = option("csv", "Beside the metrics-stage{k}.jsonl record: csv (metrics-stage{k}.csv), "
                         "tensorboard (the CSV and TensorBoard events in RUN/tb/stage{k}/) or none",
                         choices=LOGGERS)

    def __post_init__(self) -> None:
        if self.val_split == "":
            self.val_split = None

    def check(self, where: str | Path | None = None) -> None:
        """Reject values that cannot train, naming the field."""
        positive = {"epochs": self.epochs, "batch_size": self.batch_size, "val_k": self.val_k}
        for name, value in positive.items():
            if not isinstance(value, int) or value < 1:
                raise AdmbenchError(f"train.{name} must be a positive integer, got {value!r}", where)
        for name in ("lr", "weight_decay"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise AdmbenchError(f"train.{name} must be a finite number, got {value!r}", where)
        if self.lr <= 0 or self.weight_decay < 0:
            raise AdmbenchError(f"train.lr must be > 0 and weight_decay >= 0 (got {self.lr}, {self.weight_decay})", where)
        if self.lr_schedule not in LR_SCHEDULES:
            raise AdmbenchError(f"train.lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got "
                                f"{self.lr_schedule!r}", where)
        if self.max_steps is not None and self.max_steps < 1:
            raise AdmbenchError(f"train.max_steps must be >= 1, got {self.max_steps}", where)
        if self.checkpoint_every < 0:
            raise AdmbenchError(f"train.checkpoint_every must be >= 0, got {self.checkpoint_every}", where)
        if self.logger not in LOGGERS:
            raise AdmbenchError(f"train.logger must be csv, tensorboard or none, got {self.logger!r}", where)
        if self.val_scenes is not None and self.val_scenes < 1:
            raise AdmbenchError(f"train.val_scenes must be >= 1, got {self.val_scenes}", where)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, overrides: Mapping[str, Any], where: str | Path | None = None) -> TrainConfig:
        """A copy with ``overrides`` applied; unknown keys are an AdmbenchError naming ``where``."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise AdmbenchError(f"unknown [train] setting(s) {', '.join(unknown)} (known: {', '.join(sorted(names))})", where)
        return dataclasses.replace(self, **dict(overrides))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], where: str | Path | None = None) -> TrainConfig:
        return cls().replace(values, where)


def read_config_file(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``([model] dict, [train] dict)`` of a TOML file; anything else in it is an error."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise AdmbenchError("config file not found", path) from exc
    except tomllib.TOMLDecodeError as exc:
        raise AdmbenchError(f"not valid TOML: {exc}", path) from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise AdmbenchError(f"cannot read the config file ({exc})", path) from None
    except RecursionError:
        raise AdmbenchError("nested too deeply to read (arrays or tables inside one another past the TOML "
                            "reader's limit)", path) from None
    extra = sorted(set(doc) - {"model", "train"})
    if extra:
        raise AdmbenchError(f"unknown section(s) {', '.join(extra)}; expected [model] and [train]", path)
    model, train = doc.get("model", {}), doc.get("train", {})
    if not isinstance(model, dict) or not isinstance(train, dict):
        raise AdmbenchError("[model] and [train] must be tables", path)
    TrainConfig().replace(train, path)  # validate the keys now, naming the file
    return model, train
