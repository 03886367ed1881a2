"""The running means of one epoch's loss terms and timings, kept in the checkpoint so that a resumed
epoch reports what the uninterrupted one would have."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch


class _EpochStats:
    """Running sums for one epoch; kept in checkpoints so a resumed epoch reports the whole epoch."""

    def __init__(self, state: Mapping[str, Any] | None = None) -> None:
        state = state or {}
        self.terms: dict[str, float] = dict(state.get("terms", {}))
        self.steps = int(state.get("steps", 0))
        self.scenes = int(state.get("scenes", 0))
        self.data_time = float(state.get("data_time", 0.0))
        self.step_time = float(state.get("step_time", 0.0))
        self._pending: dict[str, torch.Tensor] = {}

    def add(self, terms: Mapping[str, torch.Tensor], scenes: int, data_time: float, step_time: float) -> None:
        for k, v in terms.items():
            v = v.detach().float()
            self._pending[k] = self._pending[k] + v if k in self._pending else v
        self.steps += 1
        self.scenes += scenes
        self.data_time += data_time
        self.step_time += step_time

    def _flush(self) -> None:
        for k, v in self._pending.items():
            self.terms[k] = self.terms.get(k, 0.0) + float(v)
        self._pending = {}

    def state(self) -> dict[str, Any]:
        self._flush()
        return {"terms": dict(self.terms), "steps": self.steps, "scenes": self.scenes,
                "data_time": self.data_time, "step_time": self.step_time}
