"""The training loop: one function, :func:`train`, for stage 1, stage 2 and one-stage baselines.

The loop never looks inside a model: it asks the zoo model for the parameters of a stage
(``configure_stage``), back-propagates ``losses(batch, stage)["loss"]``, and validates with
``predict``.  What it owns is everything around that: devices and DDP, the optimiser and schedule,
checkpoints that make ``--resume`` continue bit-for-bit, and the per-epoch record.

Resume model: a checkpoint is taken *between* optimiser steps and stores the model, optimiser,
scheduler, every rank's RNG states, the epoch, and the number of batches already consumed in that
epoch.  The loader's order is a pure function of (seed, epoch, rank), so a resumed run re-creates
the epoch's iterator and skips the consumed batches; from there it draws the same batches and the
same random numbers as the uninterrupted run, hence (on CPU) the same losses.
"""

from __future__ import annotations

import contextlib
import gc
import math
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from admbench.core.atomic import make_dirs
from admbench.core.memory import retain_freed_memory
from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.base import ForecastModel
from admbench.models.checkpoint import (
    build_model_from_dict,
    load_checkpoint,
    load_state,
    model_config_dict,
)
from admbench.shards.shardset import ShardSet
from admbench.training.config import TrainConfig
from admbench.training.distributed import DistContext
from admbench.training.epoch_stats import _EpochStats
from admbench.training.metrics_log import MetricsLog
from admbench.training.optim import build_optimizer, cosine_schedule
from admbench.training.resume import RunState
from admbench.training.rng import seed_everything
from admbench.training.setup import (
    Loader,
    _has_split,
    _resolve_config,
    _run_lock,
    open_loader,
    set_deterministic,
)
from admbench.training.tb_log import EventLog
from admbench.training.validate import validate

DEFAULT_MODEL = "adm"
STAGE1_VAL_DDIM_STEPS = 10


@dataclass
class TrainResult:
    run_dir: Path
    stage: int
    checkpoint: Path | None  # RUN/stage{k}.pt (None on ranks other than 0)
    best_checkpoint: Path | None  # RUN/stage{k}-best.pt when validation ran
    step: int  # optimiser steps done in total (including before a resume)
    epoch: int  # epochs completed
    losses: list[float] = field(default_factory=list)  # total loss of each step run by this call
    epochs: list[dict[str, Any]] = field(default_factory=list)  # metrics rows logged by this call
    stopped_early: bool = False  # max_steps reached before the last epoch ended


class _StageLoss(nn.Module):
    """``forward(batch) = model.losses(batch, stage)``: DDP only syncs gradients through forward()."""

    def __init__(self, model: ForecastModel, stage: int) -> None:
        super().__init__()
        self.model = model
        self.stage = stage

    def forward(self, batch: Batch) -> dict[str, torch.Tensor]:
        return self.model.losses(batch, self.stage)


def train(
    shards: str | Path | None = None,
    out: str | Path | None = None,
    *,
    stage: int = 1,
    model: str | None = None,
    model_config: Mapping[str, Any] | None = None,
    init_from: str | Path | None = None,
    init_encoder_from: str | Path | None = None,
    config: TrainConfig | Mapping[str, Any] | None = None,
    resume: bool = False,
    train_loader: Loader | None = None,
    val_loader: Loader | None = None,
    argv: Sequence[str] | None = None,
) -> TrainResult:
    """Train ``model`` (zoo name, default ``adm``) for ``stage`` on ``shards``; write RUN=``out``.

    * stage 1: a fresh model built from ``model_config`` (a ``[model]`` dict for the zoo).
    * stage 2: ``init_from`` is a stage-1 checkpoint; its model and config are used, with
      ``model_config`` keys layered on top (e.g. an encoder-freezing switch); ``out`` defaults to
      the checkpoint's folder.  ``model``, if given, must match the checkpoint.
    * ``init_encoder_from``: stage 1 of a fresh model starts its HiVT encoder from this checkpoint's
      (:mod:`admbench.training.encoder_init`; ignored on ``resume``, which continues the stored weights).
    * ``config``: a full :class:`TrainConfig`, or a dict of overrides on top of the defaults
      (on ``resume``: on top of the stored config; schedule-defining fields may not change).
    * ``resume``: continue from RUN/stage{k}.pt when it exists (else start fresh).
    * ``train_loader``/``val_loader``: ready loaders instead of ``shards`` (library use, tests).

    Under torchrun (WORLD_SIZE > 1) this joins the process group and trains with DDP; rank 0
    writes checkpoints and logs.  Returns a :class:`TrainResult` (on every rank).
    """
    if stage not in (1, 2):
        raise AdmbenchError(f"--stage must be 1 or 2, got {stage}")
    if init_from is not None and stage != 2:
        raise AdmbenchError("--from starts stage 2 from a stage-1 checkpoint; use it with --stage 2")
    if init_encoder_from is not None and stage != 1:
        raise AdmbenchError("--init-encoder-from starts stage 1's encoder; stage 2 takes the stage-1 checkpoint's")
    run_dir = Path(out) if out is not None else Path(init_from).parent if init_from is not None else None
    if run_dir is None:
        raise AdmbenchError("--out RUN is required (stage 2 defaults to the folder of --from)")
    latest = run_dir / f"stage{stage}.pt"
    stored = load_checkpoint(latest, expect_stage=stage) if resume and latest.exists() else None
    if stage == 2 and init_from is None and stored is None:
        raise AdmbenchError("stage 2 needs --from RUN/stage1.pt (or --resume with RUN/stage2.pt present)")
    if shards is None and train_loader is None:
        raise AdmbenchError("--shards is required")
    if shards is not None and not Path(shards).is_dir():
        raise AdmbenchError("shard directory not found", shards)
    cfg = _resolve_config(config, stored["train_config"] if stored else None, latest if stored else None)

    ctx = DistContext.from_env(cfg.device)
    retain_freed_memory()  # each step re-allocates the same activations: reuse them (core/memory.py)
    threads = torch.get_num_threads()
    deterministic = (torch.are_deterministic_algorithms_enabled(),
                     torch.is_deterministic_algorithms_warn_only_enabled())
    run: _Run | None = None
    try:
        if cfg.num_threads:
            torch.set_num_threads(cfg.num_threads)
        if cfg.deterministic and ctx.device.type == "cpu":
            set_deterministic(True, warn_only=True)
        run = _Run(ctx, cfg, run_dir, stage, model, model_config, init_from, stored, shards,
                   train_loader, val_loader, argv, init_encoder_from)
        result = run.run()
        # every rank leaves together, after rank 0 has written its last checkpoint: a caller that
        # chains stage 2 onto stage 1 in the same group reads a finished stage1.pt on every rank, and
        # no rank tears its process group down while another still talks to it
        ctx.barrier()
        return result
    finally:
        if ctx.distributed:
            # free the DDP wrapper (its reducer keeps gloo work objects holding tensors) now, while the
            # group and the interpreter are alive: freed at interpreter exit they abort the process
            run = None
            gc.collect()
        torch.set_num_threads(threads)
        set_deterministic(deterministic[0], warn_only=deterministic[1])
        ctx.close()


class _Run(RunState):
    """One call of :func:`train` (state that the helpers share)."""

    def __init__(self, ctx: DistContext, cfg: TrainConfig, run_dir: Path, stage: int, model: str | None,
                 model_config: Mapping[str, Any] | None, init_from: str | Path | None,
                 stored: dict[str, Any] | None, shards: str | Path | None, train_loader: Loader | None,
                 val_loader: Loader | None, argv: Sequence[str] | None,
                 init_encoder_from: str | Path | None = None) -> None:
        self.ctx, self.cfg, self.run_dir, self.stage = ctx, cfg, run_dir, stage
        self.init_encoder_from = None if init_encoder_from is None else str(init_encoder_from)
        self.latest = run_dir / f"stage{stage}.pt"
        self.best_path = run_dir / f"stage{stage}-best.pt"
        self.init_from = None if init_from is None else str(init_from)
        self.stored, self.shards, self.argv = stored, shards, argv
        seed_everything(cfg.seed)  # model initialisation is the same on every rank and every run
        self.model = self._build_model(model, model_config)
        if shards is not None:
            from admbench.inference.load import check_fits_shards

            check_fits_shards(self.model, shards)  # a radius other than the shards' is refused
        self.model_name = self.model.name
        self.model_config = model_config_dict(self.model)
        if stage not in self.model.stages:
            raise AdmbenchError(f"model {self.model_name!r} trains in stage(s) "
                                f"{', '.join(map(str, self.model.stages))}; --stage {stage} does not apply")
        trainable = list(self.model.configure_stage(stage))
        keep = {id(p) for p in trainable}
        for p in self.model.parameters():  # what the stage does not train needs no gradient (and DDP skips it)
            p.requires_grad_(id(p) in keep)
        if not trainable:
            raise AdmbenchError(f"model {self.model_name!r} has no parameters to train in stage {stage}")
        self.model.to(ctx.device)
        self.model.train()
        self.module: nn.Module = _StageLoss(self.model, stage)
        if ctx.distributed:
            self.module = nn.parallel.DistributedDataParallel(
                self.module, device_ids=[ctx.device.index] if ctx.device.type == "cuda" else None,
                find_unused_parameters=cfg.find_unused_parameters)
        self.train_loader = train_loader or open_loader(
            shards, cfg.train_split, cfg.batch_size, shuffle=cfg.shuffle, seed=cfg.seed, rank=ctx.rank,
            world_size=ctx.world_size, drop_last=cfg.drop_last)
        self.val_loader = val_loader
        if self.val_loader is None and cfg.val_split and ctx.is_main and shards is not None:
            if _has_split(shards, cfg.val_split):
                self.val_loader = open_loader(shards, cfg.val_split, cfg.batch_size, shuffle=False, seed=cfg.seed,
                                              rank=0, world_size=1, drop_last=False)
            else:
                print(f"admbench train: no {cfg.val_split!r} split in {shards}; no validation, no -best checkpoint",
                      file=sys.stderr)
        if shards is not None:  # every shard this run reads, checked before the first step (not after an epoch)
            ShardSet.open(shards).verify_files(
                [cfg.train_split] + ([cfg.val_split] if self.val_loader is not None and val_loader is None else []))
        self.val_sampler, self.val_steps = cfg.val_sampler, cfg.val_steps
        if self.val_sampler is None and stage < max(self.model.stages):
            # the model's default sampler belongs to its last stage (ADM's needs the stage-2 estimator);
            # earlier stages are judged by a short DDIM run of the denoiser they train
            self.val_sampler, self.val_steps = "ddim", cfg.val_steps or STAGE1_VAL_DDIM_STEPS
        self.steps_per_epoch = ctx.min_int(len(self.train_loader))
        if self.steps_per_epoch < 1:
            raise AdmbenchError(f"no training batches in split {cfg.train_split!r}", shards)
        self.total_steps = cfg.epochs * self.steps_per_epoch
        self.optimizer = build_optimizer(self.model, trainable, cfg.lr, cfg.weight_decay)
        self.scheduler = cosine_schedule(self.optimizer, self.total_steps, self.steps_per_epoch, cfg.lr_schedule)
        self.step = self.epoch = self.position = 0
        self.best: float | None = None
        self.stats = _EpochStats()
        self.log = MetricsLog(run_dir, stage, csv=cfg.logger != "none")
        self.events: EventLog | None = None  # opened by run() on the main rank
        if stored is not None:
            self._restore(stored)
        else:
            seed_everything(cfg.seed + ctx.rank)  # ranks draw different noise for their shards
        self.autocast = (torch.autocast(device_type=ctx.device.type, dtype=torch.bfloat16)
                         if cfg.bf16 else contextlib.nullcontext())

    # -- setup -------------------------------------------------------------------------------------

    def _build_model(self, name: str | None, overrides: Mapping[str, Any] | None) -> ForecastModel:
        if self.stored is not None:
            s = self.stored
            if name is not None and name != s["model_name"]:
                raise AdmbenchError(f"checkpoint of model {s['model_name']!r}, --model says {name!r}", self.latest)
            net = build_model_from_dict(s["model_name"], s["model_config"], self.latest)
            if overrides and model_config_dict(build_model_from_dict(
                    s["model_name"], {**s["model_config"], **overrides}, self.latest)) != model_config_dict(net):
                raise AdmbenchError("--resume cannot change the [model] config", self.latest)
            load_state(net, s["model_state"], self.latest)
            return net
        if self.init_from is not None:
            src = load_checkpoint(self.init_from, expect_model=name, expect_stage=1)
            net = build_model_from_dict(src["model_name"], {**src["model_config"], **(overrides or {})},
                                        self.init_from)
            load_state(net, net.from_earlier_stage(src["model_state"]), self.init_from)
            return net
        encoder_state = None
        if self.init_encoder_from is not None:
            from admbench.training.encoder_init import encoder_overrides, read_encoder

            shape, encoder_state = read_encoder(self.init_encoder_from)
            overrides = encoder_overrides(shape, overrides, self.init_encoder_from)
        # a fresh model takes its time axis from the shards it trains on (50 / 60 steps on Argoverse 2);
        # a [model] config that names other lengths is kept, and refused by check_fits_shards below
        if self.shards is not None:
            from admbench.inference.load import shard_lengths

            overrides = {**shard_lengths(self.shards), **(overrides or {})}
        net = build_model_from_dict(name or DEFAULT_MODEL, overrides)
        if encoder_state is not None:
            from admbench.training.encoder_init import load_encoder

            load_encoder(net, encoder_state, self.init_encoder_from)
        return net

    # -- the loop ----------------------------------------------------------------------------------

    def _progress(self):  # noqa: ANN202 - a tqdm bar or its log-line stand-in
        from admbench.core.progress import progress_bar

        show = self.cfg.progress if self.ctx.is_main else False
        return progress_bar(self.total_steps, f"{self.model_name} stage {self.stage}", unit="step", show=show,
                            initial=self.step)

    def _batches(self) -> Iterator[Batch]:
        """This epoch's batches after the ``position`` already consumed (same order as before a resume)."""
        self.train_loader.set_epoch(self.epoch)
        it = iter(self.train_loader)
        for _ in range(self.position):
            next(it)
        return it

    def run(self) -> TrainResult:
        if not self.ctx.is_main:
            return self._loop()
        make_dirs(self.run_dir)
        with _run_lock(self.run_dir, self.stage):
            # first, so that a missing tensorboard package is reported before anything in RUN changes
            self.events = EventLog(self.run_dir, self.stage, enabled=self.cfg.logger == "tensorboard",
                                   resume_step=self.step if self.stored is not None else None)
            try:
                # a resumed run drops rows a killed run logged after its last checkpoint; a fresh run in an
                # existing RUN replaces that stage's record and its stale -best checkpoint
                self.log.truncate_from(self.epoch)
                if self.stored is None and self.best_path.exists():
                    self.best_path.unlink()
                self._write_run_config()
                return self._loop()
            finally:
                self.events.close()

    def _loop(self) -> TrainResult:
        cfg, ctx = self.cfg, self.ctx
        result = TrainResult(self.run_dir, self.stage, None, None, self.step, self.epoch)
        stop = cfg.max_steps is not None and self.step >= cfg.max_steps
        bar = self._progress()
        try:
            while self.epoch < cfg.epochs and not stop:
                batches = self._batches()
                epoch_start = time.perf_counter()
                saved_at = -1  # step of the last mid-epoch checkpoint
                while self.position < self.steps_per_epoch:
                    t0 = time.perf_counter()
                    try:
                        batch = next(batches)
                    except StopIteration:
                        break
                    batch = batch.to(ctx.device, non_blocking=True)
                    t1 = time.perf_counter()
                    lr = self.optimizer.param_groups[0]["lr"]
                    loss_value, terms = self._step(batch)
                    t2 = time.perf_counter()
                    if self.events is not None:
                        self.events.step(self.step, loss_value, lr)
                    self.stats.add(terms, batch.num_scenes, t1 - t0, t2 - t0)
                    result.losses.append(loss_value)
                    bar.update(1)
                    if self.step % 10 == 0 or self.position == self.steps_per_epoch:
                        rate = self.stats.scenes / max(self.stats.step_time, 1e-9) * ctx.world_size
                        bar.set_postfix(loss=f"{loss_value:.4f}", scenes_s=f"{rate:.1f}", epoch=self.epoch)
                    stop = cfg.max_steps is not None and self.step >= cfg.max_steps
                    if self.position < self.steps_per_epoch and (
                            stop or (cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0)):
                        self._save()
                        saved_at = self.step
                    if stop:
                        break
                if self.position >= self.steps_per_epoch or not stop:  # done, or the loader ran dry early
                    result.epochs.append(self._end_epoch(time.perf_counter() - epoch_start))
                elif self.step != saved_at:
                    self._save()
        finally:
            bar.close()
        result.step, result.epoch = self.step, self.epoch
        result.stopped_early = self.epoch < cfg.epochs
        if ctx.is_main:
            result.checkpoint = self.latest
            result.best_checkpoint = self.best_path if self.best_path.exists() else None
        return result

    def _step(self, batch: Batch) -> tuple[float, dict[str, torch.Tensor]]:
        with self.autocast:
            terms = self.module(batch)
        if "loss" not in terms:
            raise RuntimeError(f"{self.model_name}.losses() returned {sorted(terms)} without 'loss'")
        loss = terms["loss"]
        value = float(loss.detach())
        if not math.isfinite(value):  # before the update: the last checkpoint stays the last good state
            raise AdmbenchError(f"loss became {value} at step {self.step + 1} (epoch {self.epoch}); "
                                f"lower --lr or check the data", self.run_dir)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.scheduler.step()
        self.step += 1
        self.position += 1
        return value, {k: v.detach() for k, v in terms.items()}

    def _end_epoch(self, wall: float) -> dict[str, Any]:
        cfg, ctx = self.cfg, self.ctx
        st = self.stats.state()
        keys = sorted(st["terms"], key=lambda k: (k != "loss", k))  # total first, then the terms
        sums = ctx.sum_floats([st["terms"][k] for k in keys] + [st["steps"], st["scenes"]])
        steps = max(sums[-2], 1.0)
        row: dict[str, Any] = {"epoch": self.epoch, "step": self.step,
                               "lr": float(self.scheduler.get_last_lr()[0])}
        row.update({k: sums[i] / steps for i, k in enumerate(keys)})
        row["scenes"] = int(sums[-1])
        row["scenes_per_s"] = sums[-1] / max(st["step_time"], 1e-9)
        row["data_time_share"] = st["data_time"] / max(st["step_time"], 1e-9)
        row["epoch_time_s"] = wall
        is_best = False
        if ctx.is_main and self.val_loader is not None:
            t0 = time.perf_counter()
            val = validate(self.model, self.val_loader, ctx.device, k=cfg.val_k, max_scenes=cfg.val_scenes,
                           sampler=self.val_sampler, steps=self.val_steps, seed=cfg.seed)
            bad = sorted(k for k, v in val.items() if isinstance(v, float) and not math.isfinite(v))
            if bad:  # before the checkpoint: the last one saved stays the last good state
                raise AdmbenchError(f"validation {', '.join(bad)} not finite at epoch {self.epoch} (step {self.step}): "
                                    f"the model diverged; lower --lr or check the data", self.run_dir)
            row.update(val)
            if val:
                row["val_time_s"] = time.perf_counter() - t0
                if self.best is None or val["val_minFDE"] < self.best:
                    self.best = float(val["val_minFDE"])
                    is_best = True
        ctx.barrier()
        self.epoch += 1
        self.position = 0
        self.stats = _EpochStats()
        self._save(metrics=row, best=is_best)
        if ctx.is_main:
            self.log.append(row)
            if self.events is not None:
                self.events.epoch(row)
        return row
