"""Tiny stand-ins for the training tests: a two-stage ForecastModel, a zoo that knows it, and an
in-memory loader with SceneLoader's interface (seeded order per epoch, rank sharding).

The DDP test runs them under torchrun through :mod:`tests.helpers.ddp_worker`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import torch
from torch import nn

from admbench.data.batch import Batch, collate
from admbench.models.base import Forecast, ForecastModel
from admbench.models.random_scene import random_scene


@dataclass
class TinyConfig:
    hidden: int = 8
    dropout: float = 0.1
    freeze_encoder: bool = False


class TinyModel(ForecastModel):
    """Encoder -> 'denoiser' (stage 1, noise from the global RNG) and 'estimator' (stage 2)."""

    name = "tiny"
    stages = (1, 2)

    def __init__(self, config: TinyConfig) -> None:
        super().__init__()
        self.config = config
        h = config.hidden
        self.encoder = nn.Sequential(nn.Linear(40, h), nn.LayerNorm(h), nn.ReLU(), nn.Dropout(config.dropout))
        self.token = nn.Parameter(torch.zeros(h))
        self.denoiser = nn.Linear(h + 60, 60)
        self.estimator = nn.Linear(h, 60)

    def _embed(self, batch: Batch) -> torch.Tensor:
        return self.encoder(batch.x.reshape(-1, 40)) + self.token

    def configure_stage(self, stage: int) -> list[nn.Parameter]:
        if stage == 1:
            train = [*self.encoder.parameters(), self.token, *self.denoiser.parameters()]
        else:
            train = list(self.estimator.parameters())
            if not self.config.freeze_encoder:
                train += [*self.encoder.parameters(), self.token]
        keep = {id(p) for p in train}
        for p in self.parameters():
            p.requires_grad_(id(p) in keep)
        return train

    def losses(self, batch: Batch, stage: int) -> dict[str, torch.Tensor]:
        h = self._embed(batch)
        y = batch.y.reshape(-1, 60)
        if stage == 1:
            noise = torch.randn_like(y)
            mse = ((self.denoiser(torch.cat([h, y + noise], -1)) - noise) ** 2).mean()
            return {"loss": mse, "eps_mse": mse}
        prior = self.estimator(h)
        refined = prior - self.denoiser(torch.cat([h, prior], -1))
        reg = (refined - y).abs().mean()
        return {"loss": reg, "reg": reg}

    @torch.no_grad()
    def predict(self, batch: Batch, k: int = 6, actor_index: torch.Tensor | None = None, sampler: str | None = None,
                steps: int | None = None, generator: torch.Generator | None = None) -> Forecast:
        idx = batch.agent_index if actor_index is None else actor_index
        base = self.estimator(self._embed(batch)[idx])
        noise = torch.randn((len(idx), k, 60), generator=generator, device=base.device)
        traj = (base[:, None] + noise).reshape(len(idx), k, 30, 2)
        return Forecast(idx, traj, torch.full((len(idx), k), 1.0 / k))


def _config_from_dict(name: str, d: dict[str, Any]) -> TinyConfig:
    known = {f.name for f in dataclasses.fields(TinyConfig)}
    if set(d) - known:
        raise ValueError(f"unknown keys {sorted(set(d) - known)}")
    return TinyConfig(**d)


def _build_model(name: str, config: TinyConfig | None = None) -> TinyModel:
    if name != "tiny":
        raise KeyError(name)
    return TinyModel(config or TinyConfig())


FAKE_ZOO = SimpleNamespace(MODEL_NAMES=("tiny",), default_config=lambda name: TinyConfig(),
                           config_from_dict=_config_from_dict, build_model=_build_model)


def install_fake_zoo() -> None:
    """Point admbench.models.checkpoint's zoo lookup at the tiny model (tests use monkeypatch instead)."""
    import admbench.models.checkpoint

    admbench.models.checkpoint._zoo = lambda: FAKE_ZOO


class MemoryLoader:
    """SceneLoader's interface over in-memory scenes: order = f(seed, epoch); rank r takes every
    world_size-th scene (padded by wrap-around so every rank has the same count)."""

    def __init__(self, scenes: list, batch_size: int, shuffle: bool = True, seed: int = 0, rank: int = 0,
                 world_size: int = 1, drop_last: bool = False) -> None:
        self.scenes, self.batch_size, self.shuffle, self.seed = scenes, batch_size, shuffle, seed
        self.rank, self.world_size, self.drop_last, self.epoch = rank, world_size, drop_last, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _indices(self) -> list[int]:
        n = len(self.scenes)
        order = (torch.randperm(n, generator=torch.Generator().manual_seed(self.seed + self.epoch)).tolist()
                 if self.shuffle else list(range(n)))
        per_rank = -(-n // self.world_size)
        order = (order * 2)[: per_rank * self.world_size]
        return order[self.rank :: self.world_size]

    def __len__(self) -> int:
        n = len(self._indices())
        return n // self.batch_size if self.drop_last else -(-n // self.batch_size)

    def __iter__(self):
        idx = self._indices()
        for b in range(len(self)):
            yield collate([self.scenes[i] for i in idx[b * self.batch_size : (b + 1) * self.batch_size]])


def make_scenes(count: int, seed: int = 0, actors: int = 4, lanes: int = 6) -> list:
    """``count`` small random scenes (seq ids seed * 1000 + i), the tiny model's training data."""
    import numpy as np

    rng = np.random.default_rng(seed)
    return [random_scene(rng, num_actors=actors, num_lanes=lanes, seq_id=seed * 1000 + i) for i in range(count)]
