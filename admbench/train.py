"""Stage 1 / stage 2 training (the design's ``admbench.train``); the code lives in :mod:`admbench.training`."""

from admbench.training import TrainConfig, TrainResult, read_config_file, train

__all__ = ["TrainConfig", "TrainResult", "read_config_file", "train"]
