"""Building blocks shared by the encoder, heads and estimators: embeddings, sparse attention, init.

Sparse attention is written with ``index_add_``/``scatter_reduce_`` over explicit edge lists
(dst, src), so no graph library is needed and nothing dense of size N x N or N x L is ever built.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def init_weights(module: nn.Module) -> None:
    """HiVT's initialisation: xavier-uniform Linear weights, zero biases, unit LayerNorm, N(0, 0.02)
    embeddings (learned tokens are initialised by their owners)."""
    if isinstance(module, nn.Linear):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
    elif isinstance(module, nn.Embedding):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)


def mlp(sizes: list[int], norm_last: bool = False) -> nn.Sequential:
    """Linear -> LN -> ReLU between every pair of sizes, a plain Linear at the end."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers += [nn.LayerNorm(sizes[i + 1]), nn.ReLU(inplace=True)]
    if norm_last:
        layers.append(nn.LayerNorm(sizes[-1]))
    return nn.Sequential(*layers)


class SingleInputEmbedding(nn.Sequential):
    """Three Linear layers with LayerNorm, ReLU after the first two (HiVT's centre embedding)."""

    def __init__(self, in_dim: int, dim: int) -> None:
        super().__init__(
            nn.Linear(in_dim, dim), nn.LayerNorm(dim), nn.ReLU(inplace=True),
            nn.Linear(dim, dim), nn.LayerNorm(dim), nn.ReLU(inplace=True),
            nn.Linear(dim, dim), nn.LayerNorm(dim),
        )


class MultipleInputEmbedding(nn.Module):
    """Per continuous input Linear -> LN -> ReLU -> Linear, summed, plus categorical embeddings,
    then LN -> ReLU -> Linear -> LN (HiVT's neighbour/lane/relative embedding)."""

    def __init__(self, in_dims: list[int], dim: int) -> None:
        super().__init__()
        self.branches = nn.ModuleList(
            nn.Sequential(nn.Linear(d, dim), nn.LayerNorm(dim), nn.ReLU(inplace=True), nn.Linear(dim, dim))
            for d in in_dims
        )
        self.aggr = nn.Sequential(nn.LayerNorm(dim), nn.ReLU(inplace=True), nn.Linear(dim, dim), nn.LayerNorm(dim))

    def forward(self, inputs: list[torch.Tensor], extra: torch.Tensor | None = None) -> torch.Tensor:
        """Embed rows of ``inputs`` (one [E, d_i] tensor per branch); ``extra`` [E, D] is added before
        the aggregation (e.g. the summed categorical embeddings).

        The branches' last Linears accumulate into one buffer (``addmm_``) that starts from the summed
        biases and ``extra``: the same sum as branch by branch, with fewer passes over [E, D]."""
        bias = sum(b[3].bias for b in self.branches)
        out: torch.Tensor | None = None
        for branch, x in zip(self.branches, inputs):
            first, norm, _, last = branch
            h = torch.relu_(norm(first(x)))
            if out is None:
                base = bias.expand(h.shape[0], -1) if extra is None else extra + bias
                out = torch.addmm(base, h, last.weight.t())
            else:
                # in place is outside autocast: cast as autocast's addmm did for the first branch
                out = out.addmm_(h.to(out.dtype), last.weight.t().to(out.dtype))
        return self.aggr(out)


def scatter_softmax(scores: torch.Tensor, index: torch.Tensor, num_nodes: int) -> torch.Tensor:
    """Softmax of ``scores`` [E, H] over the edges sharing the same ``index`` (their destination)."""
    if scores.shape[0] == 0:
        return scores
    heads = scores.shape[1]
    idx = index[:, None].expand(-1, heads)
    peak = scores.new_full((num_nodes, heads), float("-inf"))
    peak.scatter_reduce_(0, idx, scores, reduce="amax", include_self=True)
    ex = (scores - peak.gather(0, idx)).exp()
    total = scores.new_zeros((num_nodes, heads)).index_add_(0, index, ex)
    return ex / total.gather(0, idx).clamp_min(1e-16)


class GatedGraphAttention(nn.Module):
    """HiVT's pre-LN attention block over sparse edges with a gated update and an MLP.

    Queries come from the (normed) destination embedding, keys/values from per-edge features the
    caller builds; the aggregated message m is blended with the node by a gate:
    g = sigmoid(W_ih m + W_hh c), out = m + g * (W_self c - m), then out_proj and dropout.
    """

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"hidden size {dim} is not divisible by {heads} heads")
        self.dim, self.heads = dim, heads
        self.lin_q = nn.Linear(dim, dim)
        self.lin_ih = nn.Linear(dim, dim)
        self.lin_hh = nn.Linear(dim, dim)
        self.lin_self = nn.Linear(dim, dim)
        self.out_proj = nn.Linear(dim, dim)
        self.attn_drop = nn.Dropout(dropout)
        self.proj_drop = nn.Dropout(dropout)
        self.norm1 = nn.LayerNorm(dim)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(
            nn.Linear(dim, dim * 4), nn.ReLU(inplace=True), nn.Dropout(dropout), nn.Linear(dim * 4, dim),
            nn.Dropout(dropout),
        )

    def attend(self, center: torch.Tensor, key: torch.Tensor, value: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
        """Gated attention update of the normed centres ``center`` [M, D] from edges (key/value [E, D])."""
        m, h, dh = center.shape[0], self.heads, self.dim // self.heads
        q = self.lin_q(center).view(m, h, dh)
        k, v = key.view(-1, h, dh), value.view(-1, h, dh)
        scores = (q.index_select(0, dst) * k).sum(-1) / math.sqrt(dh)  # [E, H]
        alpha = self.attn_drop(scatter_softmax(scores, dst, m))
        weighted = v * alpha[..., None]
        msg = weighted.new_zeros((m, h, dh)).index_add_(0, dst, weighted).view(m, self.dim)
        return self.update(center, msg)

    def attend_features(self, center: torch.Tensor, feats: torch.Tensor, dst: torch.Tensor, lin_k: nn.Linear,
                        lin_v: nn.Linear) -> torch.Tensor:
        """``attend(center, lin_k(feats), lin_v(feats), dst)`` with keys and values from one GEMM
        ([E, D] x [D, 2D]: one pass over the edge features instead of two)."""
        kv = torch.addmm(torch.cat([lin_k.bias, lin_v.bias]), feats, torch.cat([lin_k.weight, lin_v.weight]).t())
        return self.attend(center, kv[:, :self.dim], kv[:, self.dim:], dst)

    def update(self, center: torch.Tensor, msg: torch.Tensor) -> torch.Tensor:
        """The gated blend of the aggregated message with the node, then out_proj and dropout."""
        gate = torch.sigmoid(self.lin_ih(msg) + self.lin_hh(center))
        out = msg + gate * (self.lin_self(center) - msg)
        return self.proj_drop(self.out_proj(out))

    def feed_forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.mlp(self.norm2(x))


def sinusoidal_embedding(steps: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """[B, dim] sin/cos features of integer diffusion step indices (transformer positional style)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=steps.device, dtype=torch.float32) / half)
    args = steps.to(torch.float32)[:, None] * freqs[None, :]
    emb = torch.cat([torch.sin(args), torch.cos(args)], dim=-1)
    if dim % 2:
        emb = torch.cat([emb, emb.new_zeros(emb.shape[0], 1)], dim=-1)
    return emb
