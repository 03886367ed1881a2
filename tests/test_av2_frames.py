"""HiVT framing on Argoverse 2's time axis (50 observed, 60 future) against a loop-by-loop reference.

The reference restates HiVT's ``process_argoverse`` actor by actor in torch float32, with every
step number taken from AV2's spec (origin at the AV's step 49, heading 48 -> 49, lanes around the
actors present at step 49, future offsets from step 49), on the four real scenarios and their maps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from admbench.datasets.argoverse2.layout import scenario_files
from admbench.datasets.argoverse2.scenario import read_av2_scenario, seq_id_of, to_raw_scene
from admbench.maps.argoverse2_archive import read_av2_map
from admbench.maps.lane_index import overlaps_official
from admbench.scene.contract import TRACK_CATEGORIES
from admbench.scene.frames import build_scene, perturb_history, raw_from_scene
from admbench.scene.spec import ARGOVERSE1, ARGOVERSE2, dataset_spec
from tests.av2_support import real_cases

CASES = real_cases()
H, F, NOW = ARGOVERSE2.num_history, ARGOVERSE2.num_future, ARGOVERSE2.now


def reference(s, amap, radius: float = 50.0) -> dict:
    """HiVT's preprocessing with H = 50, one actor at a time (tracks seen in the first 50 steps)."""
    steps_total = s.positions.shape[1]
    actors = [i for i in range(s.num_tracks) if s.valid[i, :H].any()]
    n = len(actors)
    av = s.positions[s.av_index]
    origin = torch.tensor(av[NOW], dtype=torch.float)
    hv = origin - torch.tensor(av[NOW - 1], dtype=torch.float)
    theta = torch.atan2(hv[1], hv[0])
    rot = torch.tensor([[torch.cos(theta), -torch.sin(theta)], [torch.sin(theta), torch.cos(theta)]])
    x = torch.zeros(n, H + F, 2)
    pad = torch.ones(n, H + F, dtype=torch.bool)
    for node, i in enumerate(actors):
        steps = [t for t in range(steps_total) if s.valid[i, t]]
        pad[node, steps] = False
        if pad[node, NOW]:
            pad[node, H:] = True
        x[node, steps] = torch.matmul(torch.tensor(s.positions[i, steps]).float() - origin, rot)
        if len([t for t in steps if t < H]) < 2:
            pad[node, H:] = True
    positions = x.clone()
    y = torch.where((pad[:, NOW].unsqueeze(-1) | pad[:, H:]).unsqueeze(-1), torch.zeros(n, F, 2),
                    x[:, H:] - x[:, NOW].unsqueeze(-2))
    inds = [node for node, i in enumerate(actors) if s.valid[i, NOW]]
    p_now = torch.tensor(np.array([s.positions[actors[k], NOW] for k in inds])).float()
    lane_ids: set[int] = set()
    for p in p_now:
        px, py = float(p[0]), float(p[1])
        hit = overlaps_official(amap.bboxes, px - radius, py - radius, px + radius, py + radius)
        lane_ids.update(int(v) for v in amap.lane_ids[hit])
    p_now = torch.matmul(p_now - origin, rot)
    lp = []
    for lane_id in lane_ids:
        c = torch.from_numpy(np.ascontiguousarray(amap.centerline(int(amap.row_of(lane_id)))[:, :2])).float()
        lp.append(torch.matmul(c - origin, rot)[:-1])
    lp = torch.cat(lp)
    vec = lp.repeat_interleave(len(inds), dim=0) - p_now.repeat(lp.size(0), 1)
    keep = torch.norm(vec, p=2, dim=-1) < radius
    index = torch.tensor([(seg, node) for seg in range(lp.size(0)) for node in inds]).t()
    return {"positions": positions, "padding_mask": pad, "y": y, "lane_positions": lp,
            "lane_actor_index": index[:, keep], "theta": float(theta), "actors": actors}


@pytest.mark.parametrize(("split", "folder"), CASES, ids=[f"{s}-{f.name[:8]}" for s, f in CASES])
def test_real_scenes_match_reference(split: str, folder: Path) -> None:
    files = scenario_files(folder, split)
    s = read_av2_scenario(files.scenario, split=split)
    amap = read_av2_map(files.map, scenario_id=files.scenario_id)
    scene = build_scene(to_raw_scene(s), amap, split)
    scene.validate()
    ref = reference(s, amap)
    assert scene.dataset == "argoverse2" and scene.spec is ARGOVERSE2
    assert scene.positions.shape == (len(ref["actors"]), H + F, 2) and scene.x.shape[1] == H
    assert [scene.track_ids[i] for i in range(scene.num_actors)] == [s.track_ids[i] for i in ref["actors"]]
    close = {"atol": 2e-4, "rtol": 1e-6}
    np.testing.assert_allclose(scene.positions, ref["positions"].numpy(), **close)
    np.testing.assert_array_equal(scene.padding_mask, ref["padding_mask"].numpy())
    if split == "test":
        assert scene.y is None and len(scene.timestamps) == H
    else:
        np.testing.assert_allclose(scene.y, ref["y"].numpy(), **close)
    np.testing.assert_allclose(scene.lane_positions, ref["lane_positions"].numpy(), **close)
    np.testing.assert_array_equal(scene.lane_actor_index, ref["lane_actor_index"].numpy())
    assert scene.theta == pytest.approx(ref["theta"], abs=1e-6)
    np.testing.assert_array_equal(scene.origin, s.positions[s.av_index, NOW])
    # focal agent and scored agents marked
    assert scene.track_ids[scene.agent_index] == s.track_ids[s.focal_index]
    assert scene.categories[scene.agent_index] == TRACK_CATEGORIES.index("focal")
    np.testing.assert_array_equal(scene.categories, s.categories[ref["actors"]])
    assert scene.track_ids[scene.av_index] == "AV"
    assert scene.scenario_id == s.scenario_id and scene.seq_id == seq_id_of(s.scenario_id)
    # the focal agent's future offsets are its own city-frame future, rotated (float64 check)
    if split != "test":
        c, si = np.cos(scene.theta), np.sin(scene.theta)
        rot = np.array([[c, -si], [si, c]])
        fut = (s.positions[s.focal_index, H:] - s.positions[s.focal_index, NOW]) @ rot
        np.testing.assert_allclose(scene.y[scene.agent_index], fut, atol=5e-3)


@pytest.mark.parametrize(("split", "folder"), CASES[:1], ids=["train"])
def test_reframe_and_perturb_use_the_av2_window(split: str, folder: Path) -> None:
    files = scenario_files(folder, split)
    s = read_av2_scenario(files.scenario, split=split)
    amap = read_av2_map(files.map)
    scene = build_scene(to_raw_scene(s), amap, split)
    again = build_scene(raw_from_scene(scene), amap, split)
    for name in ("positions", "padding_mask", "x", "y", "lane_positions", "lane_actor_index", "categories"):
        np.testing.assert_array_equal(getattr(again, name), getattr(scene, name), err_msg=name)
    raw = raw_from_scene(scene)
    noisy = perturb_history(raw, 0.5, np.random.default_rng(0))
    changed = (noisy.positions != raw.positions).any(-1)
    assert changed[:, :H].any() and not changed[:, H:].any()


def test_spec_values() -> None:
    assert (ARGOVERSE1.num_history, ARGOVERSE1.num_future, ARGOVERSE1.now) == (20, 30, 19)
    assert (ARGOVERSE2.num_history, ARGOVERSE2.num_future, ARGOVERSE2.now) == (50, 60, 49)
    assert ARGOVERSE2.horizon_s == 6.0 and ARGOVERSE1.horizon_s == 3.0
    assert dataset_spec("av2") is ARGOVERSE2 and dataset_spec("argoverse1") is ARGOVERSE1
    from admbench.errors import AdmbenchError

    with pytest.raises(AdmbenchError, match="unknown dataset 'av3'"):
        dataset_spec("av3")
