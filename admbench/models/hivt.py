"""HiVT-128 as a one-pass baseline: the same encoder + HiVT's MLP decoder and loss.

Loss (argoverse1.md §4): over all actors with a valid future, Laplace NLL of the mode with the
smallest summed L2, plus soft-target CE on pi; one stage.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.adm import build_encoder
from admbench.models.base import Forecast, ForecastModel
from admbench.models.config import HiVTConfig
from admbench.models.heads import HiVTDecoder
from admbench.models.losses import laplace_nll, soft_target_ce, summed_l2
from admbench.models.targets import local_future


class HiVTModel(ForecastModel):
    def __init__(self, config: HiVTConfig, name: str = "hivt") -> None:
        super().__init__()
        self.name, self.config, self.stages = name, config, (1,)
        self.encoder = build_encoder(config)
        self.decoder = HiVTDecoder(config.hidden, config.num_modes, config.num_future)

    def configure_stage(self, stage: int) -> list[nn.Parameter]:
        if stage != 1:
            raise AdmbenchError(f"model {self.name} has one stage, not {stage}")
        self.requires_grad_(True)
        return list(self.parameters())

    def forward(self, batch: Batch, targets: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """loc, scale [N, K, 30, 2] and pi [N, K] for all actors, or for ``targets`` only ([A, ...])."""
        out = self.encoder(batch, targets)
        if targets is None:
            return self.decoder(out.local, out.global_)
        return self.decoder(out.local[targets], out.global_[targets])

    def losses(self, batch: Batch, stage: int = 1) -> dict[str, torch.Tensor]:
        if stage != 1:
            raise AdmbenchError(f"model {self.name} has one stage, not {stage}")
        y, mask = local_future(batch)
        loc, scale, pi = self(batch)
        sel = mask.any(-1)
        loc, scale, pi, y, mask = loc[sel], scale[sel], pi[sel], y[sel], mask[sel]
        l2 = summed_l2(loc, y, mask)
        best = l2.argmin(1)
        rows = torch.arange(loc.shape[0], device=loc.device)
        reg = laplace_nll(loc[rows, best], scale[rows, best], y, mask)
        cls = soft_target_ce(pi, l2, mask)
        return {"loss": reg + cls, "nll": reg, "cls": cls}

    @torch.inference_mode()
    def predict(self, batch: Batch, k: int = 6, actor_index: torch.Tensor | None = None, sampler: str | None = None,
                steps: int | None = None, generator: torch.Generator | None = None) -> Forecast:
        """The K decoded modes (Laplace locations) and softmax(pi); sampler/steps/generator are ignored."""
        if k != self.config.num_modes:
            raise AdmbenchError(f"model {self.name} decodes {self.config.num_modes} modes, not k={k}")
        idx = batch.agent_index if actor_index is None else actor_index.to(batch.agent_index.device)
        was_training = self.training
        self.eval()
        try:
            loc, _, pi = self(batch, idx)
        finally:
            self.train(was_training)
        return Forecast(actor_index=idx, trajectories=loc.float(), probabilities=F.softmax(pi, -1).float())
