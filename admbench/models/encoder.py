"""HiVT-style scene encoder: local (agent-agent, temporal, agent-lane) then global interaction.

Frames follow HiVT: the batch is already in each scene's frame (AV at step now = H - 1: 19 on Argoverse 1, 49 on
Argoverse 2; "step 19" below is AV1's spelling of it), and every input an
actor i sees is rotated by i's own ``R_i`` (``rotation_matrices(rotate_angles)``), so the local
embedding is invariant to rotating the scene about any point as long as ``rotate_angles`` rotate
with it (translation invariance holds exactly because only displacements enter).

Edges are built here from the batch (never stored): agent-agent edges per observed step among
actors of the same scene that are both valid and closer than ``radius``; agent-lane edges from
``lane_actor_index``; global edges between all actors of a scene valid at step 19. Attention over
all H observed steps runs as one sparse pass (node id = t * N + i).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from admbench.data.batch import Batch
from admbench.errors import AdmbenchError
from admbench.models.layers import (
    GatedGraphAttention,
    MultipleInputEmbedding,
    SingleInputEmbedding,
    inference_path,
    init_weights,
    plain_layer,
    transformer_layer_inference,
)
from admbench.scene.contract import NUM_HISTORY, RADIUS


@dataclass
class EncoderOutput:
    local: torch.Tensor  # [N, D]
    global_: torch.Tensor  # [N, D] (HiVT's global output before its Linear(D -> 6D))


def same_scene_pairs(actor_ptr: torch.Tensor, actor_scene: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """All ordered pairs (src, dst), src != dst, of actors in the same scene, without a Python loop."""
    sizes = (actor_ptr[1:] - actor_ptr[:-1])[actor_scene]  # scene size of each actor
    n = actor_scene.shape[0]
    dst = torch.repeat_interleave(torch.arange(n, device=actor_ptr.device), sizes)
    starts = torch.cumsum(sizes, 0) - sizes
    offset = torch.arange(dst.shape[0], device=actor_ptr.device) - torch.repeat_interleave(starts, sizes)
    src = actor_ptr[actor_scene][dst] + offset
    keep = src != dst
    return src[keep], dst[keep]


def rotate(v: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Row vectors v [..., 2] times R = [[cos, -sin], [sin, cos]] (HiVT's ``v @ rotate_mat``)."""
    x, y = v[..., 0], v[..., 1]
    return torch.stack([x * cos + y * sin, -x * sin + y * cos], dim=-1)


class AgentAgentLayer(nn.Module):
    """Neighbour embedding + gated attention for the AA interaction of all 20 steps at once."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.nbr_embed = MultipleInputEmbedding([2, 2], dim)
        self.lin_k = nn.Linear(dim, dim)
        self.lin_v = nn.Linear(dim, dim)
        self.block = GatedGraphAttention(dim, heads, dropout)

    def forward(self, center: torch.Tensor, nbr_inputs: list[torch.Tensor], dst: torch.Tensor) -> torch.Tensor:
        nbr = self.nbr_embed(nbr_inputs)
        x = center + self.block.attend_features(self.block.norm1(center), nbr, dst, self.lin_k, self.lin_v)
        return self.block.feed_forward(x)


class AgentLaneLayer(nn.Module):
    """Lane embedding (vectors + categorical attributes) + gated attention for the AL interaction."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.lane_embed = MultipleInputEmbedding([2, 2], dim)
        self.is_intersection_embed = nn.Embedding(2, dim)
        self.turn_direction_embed = nn.Embedding(3, dim)
        self.traffic_control_embed = nn.Embedding(2, dim)
        self.lin_k = nn.Linear(dim, dim)
        self.lin_v = nn.Linear(dim, dim)
        self.block = GatedGraphAttention(dim, heads, dropout)

    def forward(self, x: torch.Tensor, lane_inputs: list[torch.Tensor], categorical: list[torch.Tensor],
                lane: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
        """``categorical`` holds each lane segment's attributes [L], ``lane`` the segment of each edge:
        the three embeddings are summed once per segment and gathered per edge."""
        cats = (self.is_intersection_embed(categorical[0]) + self.turn_direction_embed(categorical[1])
                + self.traffic_control_embed(categorical[2]))
        emb = self.lane_embed(lane_inputs, cats.index_select(0, lane))
        x = x + self.block.attend_features(self.block.norm1(x), emb, dst, self.lin_k, self.lin_v)
        return self.block.feed_forward(x)


class GlobalLayer(nn.Module):
    """One global interactor layer: keys/values from neighbour nodes plus relative-pose edges."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.lin_k_node = nn.Linear(dim, dim)
        self.lin_k_edge = nn.Linear(dim, dim)
        self.lin_v_node = nn.Linear(dim, dim)
        self.lin_v_edge = nn.Linear(dim, dim)
        self.block = GatedGraphAttention(dim, heads, dropout)

    def forward(self, x: torch.Tensor, edge: torch.Tensor, src: torch.Tensor, dst: torch.Tensor,
                rows: torch.Tensor | None = None) -> torch.Tensor:
        """Updated x; with ``rows`` only those rows are updated and returned (edges into them only).

        The node halves of keys and values are projected per node, then gathered per edge."""
        h = self.block.norm1(x)
        if inference_path(self):
            key = torch.addmm(torch.mm(h, self.lin_k_node.weight.t()).index_select(0, src), edge,
                              self.lin_k_edge.weight.t())
            value = torch.addmm(torch.mm(h, self.lin_v_node.weight.t()).index_select(0, src), edge,
                                self.lin_v_edge.weight.t())
            bias = self.lin_v_node.bias + self.lin_v_edge.bias
            center, base = (h, x) if rows is None else (h[rows], x[rows])
            return self.block.feed_forward(base + self.block.attend_unbiased(center, key, value, bias, dst))
        key = self.lin_k_node(h).index_select(0, src) + self.lin_k_edge(edge)
        value = self.lin_v_node(h).index_select(0, src) + self.lin_v_edge(edge)
        if rows is None:
            return self.block.feed_forward(x + self.block.attend(h, key, value, dst))
        return self.block.feed_forward(x[rows] + self.block.attend(h[rows], key, value, dst))


class HiVTEncoder(nn.Module):
    """Local encoder (AA per step -> causal temporal transformer -> AL) + global interactor."""

    def __init__(self, dim: int = 128, heads: int = 8, num_aa_layers: int = 1, num_temporal_layers: int = 4,
                 num_al_layers: int = 1, num_global_layers: int = 3, radius: float = RADIUS,
                 dropout: float = 0.1, num_history: int = NUM_HISTORY) -> None:
        super().__init__()
        self.dim, self.radius, self.num_history = dim, radius, num_history
        self.center_embed = SingleInputEmbedding(2, dim)
        self.bos_token = nn.Parameter(torch.empty(num_history, dim))
        self.aa_layers = nn.ModuleList(AgentAgentLayer(dim, heads, dropout) for _ in range(num_aa_layers))
        self.padding_token = nn.Parameter(torch.empty(num_history, dim))
        self.cls_token = nn.Parameter(torch.empty(1, dim))
        self.pos_embed = nn.Parameter(torch.empty(num_history + 1, dim))
        layer = nn.TransformerEncoderLayer(dim, heads, dim * 4, dropout, batch_first=True, norm_first=True)
        self.temporal = nn.TransformerEncoder(layer, num_temporal_layers, norm=nn.LayerNorm(dim),
                                              enable_nested_tensor=False)
        mask = torch.triu(torch.full((num_history + 1, num_history + 1), float("-inf")), diagonal=1)
        self.register_buffer("causal_mask", mask, persistent=False)
        self._plain_temporal = plain_layer(layer)
        self.al_layers = nn.ModuleList(AgentLaneLayer(dim, heads, dropout) for _ in range(num_al_layers))
        self.rel_embed = MultipleInputEmbedding([2, 2], dim)
        self.global_layers = nn.ModuleList(GlobalLayer(dim, heads, dropout) for _ in range(num_global_layers))
        self.global_norm = nn.LayerNorm(dim)
        self.apply(init_weights)
        for p in (self.bos_token, self.padding_token, self.cls_token, self.pos_embed):
            nn.init.normal_(p, mean=0.0, std=0.02)

    def forward(self, batch: Batch, targets: torch.Tensor | None = None) -> EncoderOutput:
        """Embeddings of all actors, or (``targets`` given, e.g. the AGENTs at inference) only of the
        actors the targets depend on: those of the targets' scenes valid at step 19 (the global
        graph) plus the targets. Local rows outside that set are zero, and global rows are computed
        for the targets alone (the last global layer updates only them); computed rows equal a full
        pass (agent-agent neighbours enter through raw inputs only, so they need no embedding)."""
        if batch.num_history != self.num_history:
            raise AdmbenchError(f"the encoder was built for {self.num_history} observed steps, the batch has "
                                f"{batch.num_history} ({batch.dataset} scenes): use a model trained on these shards")
        cos, sin = torch.cos(batch.rotate_angles), torch.sin(batch.rotate_angles)
        n = batch.num_actors
        if targets is None:
            need = None
        else:
            scene_on = torch.zeros(batch.num_scenes, dtype=torch.bool, device=cos.device)
            scene_on[batch.actor_scene[targets]] = True
            mask = scene_on[batch.actor_scene] & ~batch.padding_mask[:, self.num_history - 1]
            mask[targets] = True
            need = mask.nonzero(as_tuple=True)[0]
        local = self.local(batch, cos, sin, need)
        glob = self.global_(batch, local, cos, sin, need, targets)
        if need is None:
            return EncoderOutput(local=local, global_=glob)
        full_l = local.new_zeros((n, self.dim)).index_copy_(0, need, local)
        full_g = glob.new_zeros((n, self.dim)).index_copy_(0, targets, glob)
        return EncoderOutput(local=full_l, global_=full_g)

    def temporal_cls(self, h: torch.Tensor) -> torch.Tensor:
        """The CLS output of the causal temporal transformer for tokens h [n, 21, D].

        Only the CLS token of the last layer is read, so that layer runs its query, output
        projection and MLP for the CLS row alone (keys/values still cover all 21 positions; under
        the causal mask the last position sees them all): the same numbers as the full layer."""
        layers = self.temporal.layers
        if inference_path(self) and self._plain_temporal:
            for layer in layers[:-1]:
                h = transformer_layer_inference(layer, h, self.causal_mask)
            return self.temporal.norm(transformer_layer_inference(layers[-1], h, self.causal_mask, last_only=True)[:, 0])
        for layer in layers[:-1]:
            h = layer(h, src_mask=self.causal_mask, is_causal=True)
        last = layers[-1]
        hn = last.norm1(h)
        cls = h[:, -1:]
        attn = last.self_attn(hn[:, -1:], hn, hn, need_weights=False)[0]
        cls = cls + last.dropout1(attn)
        cls = cls + last.dropout2(last.linear2(last.dropout(last.activation(last.linear1(last.norm2(cls))))))
        return self.temporal.norm(cls[:, 0])

    @staticmethod
    def _positions(need: torch.Tensor | None, n: int, device: torch.device) -> torch.Tensor | None:
        """Row of each actor among ``need`` (-1 if absent), None for all actors."""
        if need is None:
            return None
        inv = torch.full((n,), -1, dtype=torch.long, device=device)
        inv[need] = torch.arange(need.shape[0], device=device)
        return inv

    def local(self, batch: Batch, cos: torch.Tensor, sin: torch.Tensor,
              need: torch.Tensor | None = None) -> torch.Tensor:
        """[N, D] local embeddings ([len(need), D] for the actors ``need`` when given)."""
        n_all, t_obs = batch.num_actors, self.num_history
        inv = self._positions(need, n_all, cos.device)
        rows = slice(None) if need is None else need
        n = n_all if need is None else need.shape[0]
        valid_all = ~batch.padding_mask[:, :t_obs]  # [N, 20]
        valid = valid_all[rows]
        # centre embeddings of every (t, i), time-major
        x_rot = rotate(batch.x[rows], cos[rows, None], sin[rows, None])  # [n, 20, 2]
        center = self.center_embed(x_rot.transpose(0, 1).reshape(t_obs * n, 2)).view(t_obs, n, self.dim)
        center = torch.where(batch.bos_mask[rows].t()[..., None], self.bos_token[:, None, :], center)
        center = center.reshape(t_obs * n, self.dim)
        # AA edges of all steps: same-scene pairs, both valid at t, closer than the radius
        src, dst = same_scene_pairs(batch.actor_ptr, batch.actor_scene)
        if inv is not None:
            on = inv[dst] >= 0
            src, dst = src[on], dst[on]
        pos = batch.positions[:, :t_obs]
        rel = pos.index_select(0, src) - pos.index_select(0, dst)  # [P, 20, 2]
        keep = (valid_all.index_select(0, src) & valid_all.index_select(0, dst)
                & (rel.square().sum(-1) < self.radius ** 2))
        p_idx, t_idx = keep.nonzero(as_tuple=True)
        e_src, e_dst = src[p_idx], dst[p_idx]
        c, s = cos[e_dst], sin[e_dst]
        nbr_inputs = [rotate(batch.x[e_src, t_idx], c, s), rotate(rel[p_idx, t_idx], c, s)]
        node_dst = t_idx * n + (e_dst if inv is None else inv[e_dst])
        h = center
        for layer in self.aa_layers:
            h = layer(h, nbr_inputs, node_dst)
        # temporal: padded steps -> padding token, CLS appended, causal transformer, CLS out
        h = h.view(t_obs, n, self.dim).transpose(0, 1)  # [n, 20, D]
        h = torch.where(valid[..., None], h, self.padding_token[None])
        h = torch.cat([h, self.cls_token.expand(n, 1, self.dim)], dim=1) + self.pos_embed[None]
        h = self.temporal_cls(h)  # [n, D]
        # AL interaction over lane_actor_index (within the radius)
        lane, actor = batch.lane_actor_index[0], batch.lane_actor_index[1]
        vec = batch.lane_actor_vectors
        near = vec.square().sum(-1) < self.radius ** 2
        if inv is not None:
            near &= inv[actor] >= 0
        if not bool(near.all()):
            lane, actor, vec = lane[near], actor[near], vec[near]
        c, s = cos[actor], sin[actor]
        lane_inputs = [rotate(batch.lane_vectors[lane], c, s), rotate(vec, c, s)]
        dst_al = actor if inv is None else inv[actor]
        cats = [batch.is_intersections, batch.turn_directions, batch.traffic_controls]
        for layer in self.al_layers:
            h = layer(h, lane_inputs, cats, lane, dst_al)
        return h

    def global_(self, batch: Batch, local: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor,
                need: torch.Tensor | None = None, targets: torch.Tensor | None = None) -> torch.Tensor:
        """Global embeddings for the rows of ``local`` (all actors, or ``need``), or with ``targets``
        (a subset of ``need``) [len(targets), D] for them alone: the last layer's output is read
        only there, so it attends and runs its MLP for those rows only."""
        valid_now = ~batch.padding_mask[:, self.num_history - 1]
        src, dst = same_scene_pairs(batch.actor_ptr, batch.actor_scene)
        keep = valid_now[src] & valid_now[dst]
        inv = self._positions(need, batch.num_actors, cos.device)
        if inv is not None:
            keep &= inv[dst] >= 0  # then src (same scene, valid at 19) is needed too
        src, dst = src[keep], dst[keep]
        pos = batch.positions[:, self.num_history - 1]
        rel_pos = rotate(pos[src] - pos[dst], cos[dst], sin[dst])
        dtheta = batch.rotate_angles[src] - batch.rotate_angles[dst]
        edge = self.rel_embed([rel_pos, torch.stack([torch.cos(dtheta), torch.sin(dtheta)], -1)])
        if inv is not None:
            src, dst = inv[src], inv[dst]
        h = local
        layers = list(self.global_layers)
        last = layers.pop() if targets is not None and inv is not None and layers else None
        for layer in layers:
            h = layer(h, edge, src, dst)
        if last is None:
            return self.global_norm(h)
        rows, back = torch.unique(inv[targets], return_inverse=True)
        pos = torch.full((h.shape[0],), -1, dtype=torch.long, device=h.device)
        pos[rows] = torch.arange(rows.shape[0], device=h.device)
        on = pos[dst] >= 0
        h = last(h, edge[on], src[on], pos[dst[on]], rows)
        return self.global_norm(h)[back]
