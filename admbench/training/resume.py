"""A training run's state in and out of checkpoints: restored on resume (on the same number of ranks,
or rescaled to another), saved between optimiser steps with every rank's RNG, and the run's
``config.json`` record. :class:`RunState` is the part of the training run (``loop._Run``) that
does this."""

from __future__ import annotations

import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from admbench.core.provenance import machine_description, provenance
from admbench.errors import AdmbenchError
from admbench.models.checkpoint import (
    save_checkpoint,
)
from admbench.training.epoch_stats import _EpochStats
from admbench.training.rng import capture_rng, restore_rng, seed_everything
from admbench.training.setup import _write_json_atomic, package_versions


class RunState:
    """Checkpoint restore and save of a training run (mixed into the run, whose attributes it uses)."""

    def _restore(self, s: dict[str, Any]) -> None:
        old_world = int(s.get("world_size", 1))
        if old_world != self.ctx.world_size:
            self._restore_rescaled(s, old_world)
        else:
            if int(s["total_steps"]) != self.total_steps:
                raise AdmbenchError(
                    f"checkpoint was planned for {s['total_steps']} steps, this run has {self.total_steps} "
                    f"({self.cfg.epochs} epochs x {self.steps_per_epoch} batches): the data changed",
                    self.latest)
            self.optimizer.load_state_dict(s["optimizer"])
            self.scheduler.load_state_dict(s["scheduler"])
            self.step, self.epoch, self.position = int(s["step"]), int(s["epoch"]), int(s["position"])
        self.best = s.get("best_val_minFDE")
        self.stats = _EpochStats(s.get("epoch_stats"))
        states = s["rng"]
        if len(states) == self.ctx.world_size:
            restore_rng(states[self.ctx.rank])
        else:  # a different number of ranks: the old streams cannot be continued; reseed deterministically
            seed_everything(self.cfg.seed + self.ctx.rank + 7919 * self.step)

    def _restore_rescaled(self, s: dict[str, Any], old_world: int) -> None:
        """Continue a run checkpointed on ``old_world`` ranks on this run's number of ranks.

        The loader deals the epoch's order round-robin (rank r takes positions r, r + W, ...), so after
        ``position`` batches of B scenes on each of W ranks exactly the first ``position * B * W``
        scenes of the epoch order were consumed. On W' ranks the epoch resumes after
        ``floor(position * W / W')`` batches per rank (at most W' - 1 batches of B scenes are seen
        twice, none skipped); the step count and the cosine schedule are rebuilt for W' ranks at that
        point, so the learning rate continues from the same fraction of the run. The batch size per
        rank is locked, so the global batch becomes B * W'. AdamW's moments carry over unchanged."""
        old_spe = int(s["steps_per_epoch"])
        if abs(old_spe * old_world - self.steps_per_epoch * self.ctx.world_size) > old_world + self.ctx.world_size:
            raise AdmbenchError(
                f"checkpoint has {old_spe} batches per epoch on {old_world} rank(s), this run "
                f"{self.steps_per_epoch} on {self.ctx.world_size}: the training data changed", self.latest)
        self.optimizer.load_state_dict(s["optimizer"])
        self.epoch = int(s["epoch"])
        self.position = min(int(s["position"]) * old_world // self.ctx.world_size, self.steps_per_epoch)
        self.step = self.epoch * self.steps_per_epoch + self.position
        self.scheduler.last_epoch = self.step
        factor = self.scheduler.lr_lambdas[0](self.step)
        for group, base in zip(self.optimizer.param_groups, self.scheduler.base_lrs, strict=True):
            group["lr"] = base * factor
        self.scheduler._last_lr = [g["lr"] for g in self.optimizer.param_groups]  # noqa: SLF001 - get_last_lr()

    def _write_run_config(self) -> None:
        path = self.run_dir / "config.json"
        try:
            doc = json.loads(path.read_text()) if path.exists() else {}
        except (ValueError, RecursionError):
            doc = {}
        doc[f"stage{self.stage}"] = {
            "model": self.model_name,
            "model_config": self.model_config,
            "train": self.cfg.to_dict(),
            "stage": self.stage,
            "init_from": self.init_from,
            "init_encoder_from": self.init_encoder_from,
            "shards": None if self.shards is None else str(Path(self.shards).resolve()),
            "world_size": self.ctx.world_size,
            "device": str(self.ctx.device),
            "steps_per_epoch": self.steps_per_epoch,
            "total_steps": self.total_steps,
            "resumed_at_step": self.step if self.stored is not None else None,
            "command": list(self.argv) if self.argv is not None else None,
            "provenance": provenance(),
            "versions": package_versions(),
            "machine": machine_description(),
            "written_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        _write_json_atomic(path, doc)

    # -- checkpoints -------------------------------------------------------------------------------

    def _payload(self, metrics: Mapping[str, Any] | None) -> dict[str, Any]:
        return {
            "model_name": self.model_name,
            "model_config": self.model_config,
            "model_state": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
            "stage": self.stage,
            "step": self.step,
            "epoch": self.epoch,
            "position": self.position,
            "steps_per_epoch": self.steps_per_epoch,
            "total_steps": self.total_steps,
            "world_size": self.ctx.world_size,
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "rng": None,  # filled by _save (needs every rank)
            "epoch_stats": self.stats.state(),
            "best_val_minFDE": self.best,
            "metrics": dict(metrics or {}),
            "train_config": self.cfg.to_dict(),
            "init_from": self.init_from,
            "init_encoder_from": self.init_encoder_from,
            **provenance(),
            "versions": package_versions(),
        }

    def _save(self, metrics: Mapping[str, Any] | None = None, best: bool = False) -> None:
        rng = self.ctx.gather(capture_rng())  # collective: every rank calls _save
        if self.ctx.is_main:
            payload = self._payload(metrics)
            payload["rng"] = rng
            save_checkpoint(self.latest, payload)
            if best:
                save_checkpoint(self.best_path, payload)
