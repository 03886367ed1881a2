"""The inputs of the HiVT parity test: fixed weights under HiVT's own names and the real scenes.

``tests/data/hivt_parity.npz`` holds what HiVT's code (github.com/ZikangZhou/HiVT, run outside
this repository with torch_geometric) computed from these inputs: its state_dict's names and
shapes, the forecasts (loc, scale, pi logits), the training loss and every parameter's gradient.
The weights themselves are not stored: :func:`hivt_weights` draws them from the names, shapes and
a seed, so the test and the run of HiVT's code use the same numbers. The biases and tokens are drawn
away from zero on purpose: HiVT's init zeroes biases, and a map that put one in the wrong place
would then go unseen.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

PATH = Path(__file__).resolve().parent.parent / "data" / "hivt_parity.npz"
SEED = 23
HIDDEN = 16
HEADS = 8
CONSTANT = ("local_encoder.temporal_encoder.attn_mask",)  # a buffer both codes build themselves


def hivt_weights(names: list[str], shapes: list[tuple[int, ...]], seed: int = SEED) -> dict[str, torch.Tensor]:
    """Deterministic float32 weights for HiVT's state_dict ``names``/``shapes`` (buffers excluded):
    2-D weights U(-b, b) with HiVT's xavier bound, norm weights 1 + N(0, 0.1), biases N(0, 0.1),
    tokens and attribute tables N(0, 0.5)."""
    rng = np.random.default_rng(seed)
    out: dict[str, torch.Tensor] = {}
    for name, shape in zip(names, shapes):
        if len(shape) == 2 and name.endswith("weight"):
            fan_out, fan_in = shape
            if name.endswith("in_proj_weight"):
                fan_out = fan_in
            bound = math.sqrt(6.0 / (fan_in + fan_out))
            value = rng.uniform(-bound, bound, size=shape)
        elif len(shape) == 1 and name.endswith("weight"):
            value = 1.0 + 0.1 * rng.standard_normal(shape)
        elif name.endswith("bias"):
            value = 0.1 * rng.standard_normal(shape)
        else:
            value = 0.5 * rng.standard_normal(shape)
        out[name] = torch.from_numpy(value.astype(np.float32))
    return out


def sample_scenes(real_root: Path) -> list:
    """The five forecasting_sample scenes of the real pack, converted by admbench (HiVT's frames)."""
    from admbench.convert.convert import convert_scene
    from admbench.maps.hdmap import HDMap

    hd = HDMap(real_root / "map_files")
    files = sorted((real_root / "forecasting_sample" / "data").glob("*.csv"))
    return [convert_scene(f.read_bytes(), name=str(f), split="sample", seq_id=int(f.stem), hdmap=hd, radius=50.0)
            for f in files]


def hivt_fields(scene) -> dict[str, torch.Tensor]:  # noqa: ANN001 - a Scene
    """One scene as the fields of HiVT's ``TemporalData`` (its ``process_argoverse`` output):
    the same arrays, plus the all-pairs ``edge_index`` HiVT stores per scene."""
    n = scene.num_actors
    src, dst = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    keep = src != dst
    t = torch.from_numpy
    return {
        "x": t(scene.x), "positions": t(scene.positions), "y": t(scene.y),
        "edge_index": torch.from_numpy(np.stack([src[keep], dst[keep]]).astype(np.int64)),
        "num_nodes": n, "padding_mask": t(scene.padding_mask), "bos_mask": t(scene.bos_mask),
        "rotate_angles": t(scene.rotate_angles), "lane_vectors": t(scene.lane_vectors),
        "is_intersections": t(scene.is_intersections), "turn_directions": t(scene.turn_directions.astype(np.int64)),
        "traffic_controls": t(scene.traffic_controls), "lane_actor_index": t(scene.lane_actor_index),
        "lane_actor_vectors": t(scene.lane_actor_vectors), "agent_index": int(scene.agent_index),
        "av_index": int(scene.av_index), "seq_id": int(scene.seq_id),
    }
