"""Training: stage 1 / stage 2 loops, optimiser and schedule, resume, DDP, per-epoch logs.

``loop`` holds :func:`train`; ``optim`` the HiVT weight-decay split and cosine schedule; ``rng``
plain-data RNG states; ``distributed`` the torchrun/DDP context; ``validate`` the per-epoch
minFDE that picks the best checkpoint; ``metrics_log`` the JSONL/CSV record; ``config`` the
:class:`TrainConfig` dataclass and TOML reader.  Checkpoint I/O is :mod:`admbench.models.checkpoint`.
"""

from admbench.training.config import TrainConfig, read_config_file
from admbench.training.loop import TrainResult, train

__all__ = ["TrainConfig", "TrainResult", "read_config_file", "train"]
