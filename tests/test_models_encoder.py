"""Encoder: sparse ops, masks, rigid-motion invariance, batch equivalence."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import torch

from admbench.data.batch import collate
from admbench.models.encoder import HiVTEncoder, same_scene_pairs
from admbench.models.layers import scatter_softmax
from admbench.models.random_scene import random_scenes

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def encoder() -> HiVTEncoder:
    torch.manual_seed(0)
    return HiVTEncoder(dim=32, heads=4, num_temporal_layers=2, num_global_layers=2).eval()


def _encode(enc: HiVTEncoder, scenes: list) -> tuple[torch.Tensor, torch.Tensor]:
    with torch.no_grad():
        out = enc(collate(scenes))
    return out.local, out.global_


def test_same_scene_pairs() -> None:
    ptr = torch.tensor([0, 3, 3, 7])
    scene = torch.repeat_interleave(torch.arange(3), ptr[1:] - ptr[:-1])
    src, dst = same_scene_pairs(ptr, scene)
    got = set(zip(src.tolist(), dst.tolist()))
    want = {(i, j) for lo, hi in ((0, 3), (3, 7)) for i in range(lo, hi) for j in range(lo, hi) if i != j}
    assert got == want and len(got) == src.numel()


def test_scatter_softmax_matches_dense() -> None:
    g = torch.Generator().manual_seed(0)
    scores = torch.randn(50, 3, generator=g)
    index = torch.randint(0, 7, (50,), generator=g)
    out = scatter_softmax(scores, index, 9)
    for node in range(9):
        sel = index == node
        if sel.any():
            assert torch.allclose(out[sel], torch.softmax(scores[sel], 0), atol=1e-6)


def test_padded_inputs_change_nothing(encoder: HiVTEncoder) -> None:
    scenes = random_scenes(5, 2, num_actors=9, num_lanes=40)
    ref = _encode(encoder, scenes)
    rng = np.random.default_rng(0)
    noisy = copy.deepcopy(scenes)
    for s in noisy:
        pad = s.padding_mask
        assert pad.any()
        s.positions[pad] = rng.normal(0, 100, size=(int(pad.sum()), 2)).astype(np.float32)
        hist = pad[:, :20]
        s.x[hist] = rng.normal(0, 10, size=(int(hist.sum()), 2)).astype(np.float32)
        s.y[pad[:, 20:]] = 123.0  # the future never enters the encoder
    out = _encode(encoder, noisy)
    assert torch.allclose(ref[0], out[0], atol=1e-5) and torch.allclose(ref[1], out[1], atol=1e-5)


def test_lane_without_pairs_changes_nothing(encoder: HiVTEncoder) -> None:
    """A lane segment no actor is paired with (beyond 50 m) changes no embedding."""
    scenes = random_scenes(6, 1, num_actors=8, num_lanes=30)
    ref = _encode(encoder, scenes)[0]
    s = copy.deepcopy(scenes[0])
    s.lane_positions = np.concatenate([s.lane_positions, [[900.0, 900.0]]]).astype(np.float32)
    s.lane_vectors = np.concatenate([s.lane_vectors, [[1.0, 0.0]]]).astype(np.float32)
    s.is_intersections = np.append(s.is_intersections, True)
    s.turn_directions = np.append(s.turn_directions, np.int8(1))
    s.traffic_controls = np.append(s.traffic_controls, True)
    out = _encode(encoder, [s])
    assert torch.allclose(ref, out[0], atol=1e-5)


def _rigid(scene, phi: float, shift: tuple[float, float]):
    s = copy.deepcopy(scene)
    c, si = math.cos(phi), math.sin(phi)
    rot_t = np.array([[c, si], [-si, c]], dtype=np.float32)  # row vectors: v @ rot_t rotates by +phi
    pad = s.padding_mask
    s.positions = np.where(pad[..., None], 0.0, s.positions @ rot_t + np.array(shift, np.float32)).astype(np.float32)
    s.x = (s.x @ rot_t).astype(np.float32)
    s.y = (s.y @ rot_t).astype(np.float32)
    s.lane_positions = (s.lane_positions @ rot_t + np.array(shift, np.float32)).astype(np.float32)
    s.lane_vectors = (s.lane_vectors @ rot_t).astype(np.float32)
    s.lane_actor_vectors = (s.lane_actor_vectors @ rot_t).astype(np.float32)
    s.rotate_angles = (s.rotate_angles + phi).astype(np.float32)
    return s


def test_rigid_motion_invariance(encoder: HiVTEncoder) -> None:
    """HiVT's inputs are scene-frame displacements rotated by each actor's own heading: rotating and
    translating the whole scene (positions, displacements, lanes) and adding the rotation to every
    rotate_angle leaves local AND global embeddings unchanged."""
    scenes = random_scenes(7, 1, num_actors=10, num_lanes=50)
    ref = _encode(encoder, scenes)
    for phi, shift in ((0.7, (30.0, -12.0)), (-2.5, (0.0, 0.0)), (math.pi, (-100.0, 55.0))):
        out = _encode(encoder, [_rigid(scenes[0], phi, shift)])
        assert torch.allclose(ref[0], out[0], atol=2e-4), phi
        assert torch.allclose(ref[1], out[1], atol=2e-4), phi


def test_batch_equivalence(encoder: HiVTEncoder) -> None:
    scenes = random_scenes(8, 3, num_actors=7, num_lanes=30)
    loc, glo = _encode(encoder, scenes)
    ptr = collate(scenes).actor_ptr
    for i, s in enumerate(scenes):
        l1, g1 = _encode(encoder, [s])
        assert torch.allclose(loc[ptr[i]:ptr[i + 1]], l1, atol=1e-5)
        assert torch.allclose(glo[ptr[i]:ptr[i + 1]], g1, atol=1e-5)


def test_output_shapes_and_gradients() -> None:
    torch.manual_seed(0)
    enc = HiVTEncoder(dim=16, heads=2, num_temporal_layers=1, num_global_layers=1)
    b = collate(random_scenes(9, 2, num_actors=6, num_lanes=20))
    out = enc(b)
    assert out.local.shape == (b.num_actors, 16) and out.global_.shape == (b.num_actors, 16)
    (out.local.sum() + out.global_.sum()).backward()
    assert all(p.grad is not None for p in enc.parameters())


def test_targets_only_pass_equals_full_pass(encoder: HiVTEncoder) -> None:
    """The inference shortcut (embed only what the AGENTs depend on) changes no computed row."""
    scenes = random_scenes(10, 3, num_actors=9, num_lanes=40)
    b = collate(scenes)
    with torch.no_grad():
        full = encoder(b)
        for targets in (b.agent_index, torch.tensor([2, 5]), torch.arange(b.num_actors)):
            part = encoder(b, targets)
            assert torch.allclose(part.local[targets], full.local[targets], atol=1e-5)
            assert torch.allclose(part.global_[targets], full.global_[targets], atol=1e-5)
