"""The denoiser: a transformer over the 30 future steps, conditioned MID-style on context.

Context per trajectory = [phi_agg ; step embedding], where phi_agg = MLP(local ⊕ global) is the
aggregated actor embedding (adm-paper.md §7) and the step embedding is a sinusoidal embedding of the
integer step index t followed by a small MLP (not MID's raw beta). As in MID, the context enters
through "concat-squash" layers (h = W x * sigmoid(G c) + B c) at the input and output of a
standard pre-LN transformer encoder over the 30 positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from admbench.models.layers import (
    inference_path,
    init_weights,
    mlp,
    plain_layer,
    sinusoidal_embedding,
    transformer_layer_inference,
)
from admbench.scene.contract import NUM_FUTURE


@dataclass
class Conditioning:
    """The context's terms of one batch of rows: ContextSquash gates and shifts [B, 1, width]."""

    inp_gate: torch.Tensor
    inp_shift: torch.Tensor
    mid_gate: torch.Tensor
    mid_shift: torch.Tensor

    def rows(self, index: slice, repeats: int) -> Conditioning:
        """The rows ``index``, each repeated ``repeats`` times in place (one per sample of an actor)."""
        return Conditioning(*(x[index].repeat_interleave(repeats, 0) for x in
                              (self.inp_gate, self.inp_shift, self.mid_gate, self.mid_shift)))


class ContextSquash(nn.Module):
    """Linear(x) gated and shifted by the context."""

    def __init__(self, in_dim: int, out_dim: int, ctx_dim: int) -> None:
        super().__init__()
        self.lin = nn.Linear(in_dim, out_dim)
        self.gate = nn.Linear(ctx_dim, out_dim)
        self.shift = nn.Linear(ctx_dim, out_dim, bias=False)

    def modulation(self, ctx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(gate [B, 1, out], shift [B, 1, out]) of the context ctx [B, ctx]."""
        return torch.sigmoid(self.gate(ctx))[:, None], self.shift(ctx)[:, None]

    def modulate(self, x: torch.Tensor, mod: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        return self.lin(x) * mod[0] + mod[1]

    def forward(self, x: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        # x [B, T, in], ctx [B, ctx]
        return self.modulate(x, self.modulation(ctx))


class Aggregator(nn.Module):
    """phi_agg = MLP(local ⊕ global): the actor context the denoiser and the estimator read."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.net = mlp([2 * dim, dim, dim], norm_last=True)
        self.apply(init_weights)

    def forward(self, local: torch.Tensor, global_: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([local, global_], dim=-1))


class TransformerDenoiser(nn.Module):
    """Predicts epsilon (or x0) for [B, F, 2] noisy trajectories (F = ``num_future``, 30 on AV1) given step t [B] and phi [B, D]."""

    def __init__(self, dim: int = 128, layers: int = 3, heads: int = 4, dropout: float = 0.1,
                 num_future: int = NUM_FUTURE) -> None:
        super().__init__()
        self.dim = dim
        self.time_mlp = nn.Sequential(nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, dim))
        ctx = 2 * dim
        self.inp = ContextSquash(2, dim, ctx)
        self.pos_embed = nn.Parameter(torch.empty(num_future, dim))
        layer = nn.TransformerEncoderLayer(dim, heads, dim * 4, dropout, batch_first=True, norm_first=True)
        self.transformer = nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(dim), enable_nested_tensor=False)
        self.mid = ContextSquash(dim, dim // 2, ctx)
        self.out = nn.Linear(dim // 2, 2)
        self.apply(init_weights)
        nn.init.normal_(self.pos_embed, std=0.02)
        self._plain_layers = plain_layer(layer)

    def condition(self, t: torch.Tensor, phi: torch.Tensor) -> Conditioning:
        """Everything the context decides (step embedding, the four gate/shift terms) for rows with
        steps t [B] and contexts phi [B, D]: a sampler computes it for all its steps at once and
        reuses it, since it does not depend on the noisy sample."""
        ctx = torch.cat([phi, self.time_mlp(sinusoidal_embedding(t, self.dim))], dim=-1)
        return Conditioning(*self.inp.modulation(ctx), *self.mid.modulation(ctx))

    def denoise(self, x_t: torch.Tensor, cond: Conditioning) -> torch.Tensor:
        """The network on x_t [B, 30, 2] with precomputed conditioning (one row per trajectory)."""
        h = self.inp.modulate(x_t, (cond.inp_gate, cond.inp_shift)) + self.pos_embed[None]
        if inference_path(self) and self._plain_layers:
            for layer in self.transformer.layers:
                h = transformer_layer_inference(layer, h)
            h = self.transformer.norm(h)
        else:
            h = self.transformer(h)
        return self.out(torch.relu(self.mid.modulate(h, (cond.mid_gate, cond.mid_shift))))

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        return self.denoise(x_t, self.condition(t, phi))
