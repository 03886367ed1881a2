"""Training targets in the frame the models predict in (HiVT's: y_i @ R_i, offsets from step now = H - 1)."""

from __future__ import annotations

import torch

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.encoder import rotate


def local_future(batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
    """(y_local [N, F, 2], valid mask [N, F]); raises AdmbenchError for a batch without futures."""
    if batch.y is None:
        raise AdmbenchError(f"batch of scenes {batch.seq_id[:3].tolist()}... has no future (test split?): "
                            "it cannot be used for training")
    a = batch.rotate_angles
    y = rotate(batch.y, torch.cos(a)[:, None], torch.sin(a)[:, None])
    return y, ~batch.padding_mask[:, batch.num_history:]
