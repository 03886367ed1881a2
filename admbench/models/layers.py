"""Building blocks shared by the encoder, heads and estimators: embeddings, sparse attention, init.

Sparse attention is written with ``index_add_``/``scatter_reduce_`` over explicit edge lists
(dst, src), so no graph library is needed and nothing dense of size N x N or N x L is ever built.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def init_weights(module: nn.Module) -> None:
    """HiVT's initialisation rule (its ``utils.init_weights``), applied with ``module.apply``:
    xavier-uniform Linear weights and zero biases, unit/zero LayerNorm, N(0, 0.02) embeddings, and
    for attention the packed [3D, D] ``in_proj_weight`` drawn U(-b, b) with b = sqrt(6 / (D + D)),
    the bound of one D x D projection. PyTorch's own default draws it xavier over the packed
    matrix (b = sqrt(6 / 4D)), sqrt(2) narrower; ``apply`` visits ``out_proj`` (a Linear) before
    its attention module, as in HiVT. Learned tokens are initialised by their owners."""
    if isinstance(module, nn.Linear):
        nn.init.xavier_uniform_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)
    elif isinstance(module, nn.Embedding):
        nn.init.normal_(module.weight, mean=0.0, std=0.02)
    elif isinstance(module, nn.MultiheadAttention):
        _init_attention(module)


def _init_attention(m: nn.MultiheadAttention) -> None:
    """HiVT's rule for ``nn.MultiheadAttention`` (see :func:`init_weights`)."""
    if m.in_proj_weight is not None:
        bound = math.sqrt(6.0 / (2 * m.embed_dim))
        nn.init.uniform_(m.in_proj_weight, -bound, bound)
    else:
        for w in (m.q_proj_weight, m.k_proj_weight, m.v_proj_weight):
            nn.init.xavier_uniform_(w)
    if m.in_proj_bias is not None:
        nn.init.zeros_(m.in_proj_bias)
    nn.init.xavier_uniform_(m.out_proj.weight)
    if m.out_proj.bias is not None:
        nn.init.zeros_(m.out_proj.bias)
    for b in (m.bias_k, m.bias_v):
        if b is not None:
            nn.init.normal_(b, mean=0.0, std=0.02)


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


def inference_path(module: nn.Module) -> bool:
    """Whether ``module`` may take its inference-only fast path: under ``torch.inference_mode`` (every
    forecast runs there) and in eval mode (no dropout). Training, validation losses and gradients
    keep the original order of operations, so training stays bit-identical to the code before the
    fast paths; tests/test_models_speed.py holds both paths to the same numbers."""
    return torch.is_inference_mode_enabled() and not module.training


def transformer_layer_inference(layer: nn.TransformerEncoderLayer, x: torch.Tensor, mask: torch.Tensor | None = None,
                                last_only: bool = False) -> torch.Tensor:
    """A pre-LN ReLU ``nn.TransformerEncoderLayer`` on x [B, T, D] at inference, written out as
    plain GEMMs and one softmax: on CPU, for the short sequences here (the encoder's 21 steps, the
    denoiser's 30), PyTorch's fused inference kernel (``_transformer_encoder_layer_fwd``, with
    ``_masked_softmax`` under a mask) is slower; the numbers are the same up to float round-off.
    ``mask``: additive [T, T] (``-inf`` where a query must not look); ``last_only``: the output of
    the last position alone, [B, 1, D] (keys and values still cover all T positions)."""
    sa = layer.self_attn
    b, t, d = x.shape
    heads = sa.num_heads
    dh = d // heads
    h = F.layer_norm(x, (d,), layer.norm1.weight, layer.norm1.bias, layer.norm1.eps)
    w, bias = sa.in_proj_weight, sa.in_proj_bias
    if last_only:
        x = x[:, -1:]
        q = F.linear(h[:, -1:], w[:d], bias[:d]).view(b, 1, heads, dh).transpose(1, 2)
        k, v = F.linear(h, w[d:], bias[d:]).view(b, t, 2, heads, dh).permute(2, 0, 3, 1, 4)
        mask = None if mask is None else mask[-1:]
    else:
        q, k, v = F.linear(h, w, bias).view(b, t, 3, heads, dh).permute(2, 0, 3, 1, 4)
    scores = torch.matmul(q, k.transpose(-1, -2)).mul_(1.0 / math.sqrt(dh))
    if mask is not None:
        scores.add_(mask)
    att = torch.matmul(scores.softmax(-1), v).transpose(1, 2).reshape(b, x.shape[1], d)
    x = x + F.linear(att, sa.out_proj.weight, sa.out_proj.bias)
    h = F.layer_norm(x, (d,), layer.norm2.weight, layer.norm2.bias, layer.norm2.eps)
    return x + layer.linear2(torch.relu_(layer.linear1(h)))


def plain_layer(layer: nn.TransformerEncoderLayer) -> bool:
    """Whether :func:`transformer_layer_inference` computes ``layer``: pre-LN, ReLU, batch first."""
    return bool(layer.norm_first and layer.activation_relu_or_gelu == 1 and layer.self_attn.batch_first)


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
        ([E, D] x [D, 2D]: one pass over the edge features instead of two); at inference
        (:func:`inference_path`) :meth:`attend_unbiased` computes the same numbers with less work."""
        if inference_path(self):
            return self.attend_unbiased(center, torch.mm(feats, lin_k.weight.t()), torch.mm(feats, lin_v.weight.t()),
                                        lin_v.bias, dst)
        kv = torch.addmm(torch.cat([lin_k.bias, lin_v.bias]), feats, torch.cat([lin_k.weight, lin_v.weight]).t())
        return self.attend(center, kv[:, :self.dim], kv[:, self.dim:], dst)

    def attend_unbiased(self, center: torch.Tensor, key: torch.Tensor, value: torch.Tensor, value_bias: torch.Tensor,
                        dst: torch.Tensor) -> torch.Tensor:
        """:meth:`attend` without dropout, from keys and values whose biases are left out (``key``
        and ``value`` [E, D] are consumed: overwritten in place). Equal up to float round-off:

        - a key bias adds ``q_i . b_k`` to every score into node i (per head) alike, and the softmax
          over the edges into i does not change when all its scores shift together;
        - a value bias is added once per node instead of once per edge: without dropout the
          attention weights into a node sum to one, so sum_e alpha_e (v_e + b) = sum_e alpha_e v_e + b
          for every node with an edge (a node without one gets no message, as in :meth:`attend`);
        - so the edge GEMMs need no [E, D] bias broadcast first, the scale 1/sqrt(d_h) goes on the
          [M, D] queries instead of the [E, H] scores, and the per-edge products are taken in place.
        """
        m, h, dh = center.shape[0], self.heads, self.dim // self.heads
        q = self.lin_q(center).mul_(1.0 / math.sqrt(dh))
        scores = key.mul_(q.index_select(0, dst)).view(-1, h, dh).sum(-1)  # [E, H]
        alpha = scatter_softmax(scores, dst, m)
        weighted = value.view(-1, h, dh).mul_(alpha[..., None]).view(-1, self.dim)
        msg = weighted.new_zeros((m, self.dim)).index_add_(0, dst, weighted)
        reached = torch.zeros(m, dtype=torch.bool, device=dst.device).index_fill_(0, dst, True)
        msg[reached] += value_bias
        return self.update(center, msg)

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
