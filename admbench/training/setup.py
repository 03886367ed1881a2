"""What a training run is set up with before its first step: its config (a resumed run's locked
fields kept), its loaders, the lock on its stage, determinism without TorchInductor's import, and the
package versions it records."""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Protocol

import torch

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.shards.shardset import ShardSet
from admbench.training.config import LOCKED_ON_RESUME, TrainConfig


class Loader(Protocol):
    """What the loop needs of a loader (admbench.data.reader.SceneLoader is one)."""

    def __iter__(self) -> Iterator[Batch]: ...
    def __len__(self) -> int: ...
    def set_epoch(self, epoch: int) -> None: ...


def package_versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for name in ("torch", "numpy", "polars", "pyarrow", "tqdm", "click"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def open_loader(shards: str | Path, split: str, batch_size: int, *, shuffle: bool, seed: int, rank: int,
                world_size: int, drop_last: bool) -> Loader:
    """A :class:`admbench.data.reader.SceneLoader` over ``shards/<split>``."""
    from admbench.data.reader import SceneLoader

    return SceneLoader(shards, split, batch_size=batch_size, shuffle=shuffle, seed=seed, rank=rank,
                       world_size=world_size, drop_last=drop_last)


def _has_split(shards: str | Path, split: str) -> bool:
    """Whether the manifest lists ``split``. A split it lists but whose shards are missing or
    damaged is refused (ShardSet.open raises), never taken as "no validation"."""
    return ShardSet.open(shards).has_split(split)


@contextlib.contextmanager
def _run_lock(run_dir: Path, stage: int) -> Iterator[None]:
    """Hold RUN/.stage{k}.lock so two trainings never write the same stage's files at once."""
    from admbench.core.lock import hold_lock

    with hold_lock(run_dir / f".stage{stage}.lock", f"admbench train --stage {stage}", target=run_dir):
        yield


def _write_json_atomic(path: Path, data: Any) -> None:
    from admbench.core.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(data, indent=2, default=str) + "\n")


def _resolve_config(config: TrainConfig | Mapping[str, Any] | None, stored: Mapping[str, Any] | None,
                    where: Path | None) -> TrainConfig:
    base = TrainConfig.from_dict(stored, where) if stored is not None else TrainConfig()
    if config is None:
        cfg = base
    elif isinstance(config, TrainConfig):
        cfg = config
    else:
        cfg = base.replace(config)
    if stored is not None:
        changed = [f"{k} ({getattr(base, k)!r} -> {getattr(cfg, k)!r})"
                   for k in LOCKED_ON_RESUME if getattr(cfg, k) != getattr(base, k)]
        if changed:
            raise AdmbenchError(f"--resume cannot change {', '.join(changed)}; start a new run instead", where)
    cfg.check()
    return cfg


def set_deterministic(mode: bool, warn_only: bool) -> None:
    """``torch.use_deterministic_algorithms(mode, warn_only=...)`` without its import of TorchInductor.

    The public call imports ``torch._inductor.config`` (and with it TorchDynamo) to set inductor's
    own flag: 5 s of a 2-core CPU on every ``admbench train``, for a compiler training never uses.
    The flag that eager kernels read is set the same way here; inductor's is set too when inductor
    is already loaded (something compiled in this process), so nothing that compiles loses it."""
    import sys

    torch._C._set_deterministic_algorithms(mode, warn_only=warn_only)
    inductor_config = sys.modules.get("torch._inductor.config")
    if inductor_config is not None:
        inductor_config.deterministic = mode
