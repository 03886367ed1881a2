"""build_scene against an independent, loop-by-loop re-statement of HiVT's ``process_argoverse``.

The reference below works from CSV-like rows (file order) with torch float32 tensors, one actor
at a time, with HiVT's own calls (0-d ``torch.atan2``/``cos``/``sin``, per-actor and per-lane
``torch.matmul``, ``torch.norm``, the official box query fed HiVT's 0-d float32 tensors);
build_scene works from a RawScene, vectorised. Every field is compared EXACTLY (0 ulp): HiVT's
frames are a deterministic float32 computation, and a shard that differs from it in one bit is a
different input to the model. Each HiVT edge case has its own hand-built scene, random scenes cover
the combinations, and the real pack's 609 scenes are compared one by one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from admbench.errors import AdmbenchError
from admbench.scene.frames import build_scene, perturb_history, raw_from_scene
from admbench.scene.raw import AV_TRACK_ID
from tests.helpers.hivt import RealMap, hivt_reference, real_rows
from tests.helpers.maps import ToyMap, lane, random_map
from tests.helpers.rows import AV, STAMPS, Row, interleave, random_rows, raw_from_rows, track

# one worker runs this module and tests/test_pyg.py (pytest-xdist): both read the conftest's hivt_pack
pytestmark = pytest.mark.xdist_group("hivt-pack")

FLOAT_FIELDS = ("positions", "x", "rotate_angles", "lane_positions", "lane_vectors", "lane_actor_vectors")


def mismatches(scene, ref: dict) -> list[str]:
    """The fields in which ``scene`` differs from HiVT's output in any bit (or dtype, or shape)."""
    bad = []

    def same(name: str, mine: np.ndarray, theirs: np.ndarray) -> None:
        if mine.shape != theirs.shape or not np.array_equal(mine, theirs):
            bad.append(name)

    for name in FLOAT_FIELDS:
        mine, theirs = getattr(scene, name), ref[name].numpy()
        if mine.dtype != np.float32:
            bad.append(f"{name} dtype {mine.dtype}")
        same(name, mine, theirs)
    if ref["y"] is None:
        if scene.y is not None:
            bad.append("y")
    else:
        same("y", scene.y, ref["y"].numpy())
    for name in ("padding_mask", "bos_mask", "lane_actor_index"):
        same(name, getattr(scene, name), ref[name].numpy())
    for name in ("is_intersections", "turn_directions", "traffic_controls"):
        same(name, getattr(scene, name).astype(np.int64), ref[name].numpy().astype(np.int64))
    if np.float32(scene.theta) != ref["theta"].numpy() or scene.theta != float(ref["theta"]):
        bad.append("theta")
    # Scene.origin keeps the AV's float64 city position; HiVT's origin is its float32 rounding
    same("origin", scene.origin.astype(np.float32), ref["origin"].numpy())
    return bad


def assert_matches(scene, ref: dict) -> None:
    scene.validate()
    assert mismatches(scene, ref) == []


# ----------------------------------------------------------------------------------------------
# scene builders

AGENT = track("agent", "AGENT", range(50), start=(5.0, 3.0), vel=(0.5, 0.5))
ROAD = ToyMap([lane(101, (0, -2), (10, -2), (20, -2), (30, -2)), lane(202, (30, 5), (40, 9), (70, 12)),
               lane(303, (-300, -300), (-290, -300))])


def check(rows: list[Row], amap: ToyMap = ROAD, split: str = "train"):
    raw = raw_from_rows(rows)
    scene = build_scene(raw, amap, split)
    assert_matches(scene, hivt_reference(rows, amap, split))
    return scene


def test_future_only_actor_dropped():
    late = track("late", "OTHERS", range(25, 50), start=(3.0, 3.0))
    scene = check(interleave(AV, AGENT, late))
    assert scene.track_ids == [AV_TRACK_ID, "agent"]
    assert scene.num_actors == 2 and scene.city_positions.shape == (2, 50, 2)


def test_absent_at_19_masks_future_but_keeps_positions():
    gone = track("gone", "OTHERS", [*range(0, 19), *range(22, 50)], start=(2.0, -4.0))
    scene = check(interleave(AV, AGENT, gone))
    i = scene.track_ids.index("gone")
    assert scene.padding_mask[i, 20:].all() and not scene.padding_mask[i, :19].any()
    assert not scene.y[i].any()
    assert np.abs(scene.positions[i, 22:]).min() > 0  # HiVT never zeroes these (cloned before masking)


def test_single_observed_step():
    once = track("once", "OTHERS", [19, *range(20, 50)], start=(1.0, 1.0))
    scene = check(interleave(AV, AGENT, once))
    i = scene.track_ids.index("once")
    assert scene.rotate_angles[i] == 0 and scene.padding_mask[i, 20:].all()
    assert scene.bos_mask[i].tolist() == [s == 19 for s in range(20)]


def test_heading_from_non_adjacent_last_two_valid_steps():
    gap = track("gap", "OTHERS", [*range(0, 11), 15, 19, *range(20, 50)], start=(0.0, 10.0), vel=(0.3, -0.2))
    gap[11] = Row(gap[11].ts, "gap", "OTHERS", gap[11].x + 4.0, gap[11].y)  # step 15 off the line
    scene = check(interleave(AV, AGENT, gap))
    i = scene.track_ids.index("gap")
    d = scene.positions[i, 19] - scene.positions[i, 15]
    assert scene.rotate_angles[i] == pytest.approx(math.atan2(d[1], d[0]), abs=1e-6)
    assert not scene.x[i, 11:20].any() and scene.x[i, 1:11].any()


def test_bos_mask_patterns():
    gaps = track("gaps", "OTHERS", [0, 1, 4, 5, 6, 12, 19, *range(20, 50)], start=(-5.0, 2.0))
    late = track("late", "OTHERS", range(7, 50), start=(8.0, -1.0))
    scene = check(interleave(AV, AGENT, gaps, late))
    g, lt = scene.track_ids.index("gaps"), scene.track_ids.index("late")
    assert np.flatnonzero(scene.bos_mask[g]).tolist() == [0, 4, 12, 19]
    assert np.flatnonzero(scene.bos_mask[lt]).tolist() == [7]
    assert np.flatnonzero(scene.bos_mask[scene.av_index]).tolist() == [0]


def test_no_lane_in_range_keeps_scene_with_empty_lane_arrays():
    far = ToyMap([lane(7, (900, 900), (910, 900))])
    scene = build_scene(raw_from_rows(interleave(AV, AGENT)), far, "train")
    scene.validate()
    assert scene.num_lanes == 0 and scene.lane_actor_index.shape == (2, 0)
    assert scene.lane_actor_vectors.shape == (0, 2) and scene.turn_directions.dtype == np.int8


def test_lane_set_order_follows_hivt_insertion_order():
    # ids 9, 17, 1 share a hash slot in a small set, so the set's order depends on insertion order
    amap = ToyMap([lane(1, (-100, 0), (-95, 0)), lane(9, (100, 0), (105, 0)), lane(17, (101, 1), (106, 1))])
    west = track("west", "OTHERS", range(50), start=(-120.0, 0.0), vel=(0.0, 0.0))
    east = track("east", "OTHERS", range(50), start=(80.0, 0.0), vel=(0.0, 0.0))
    orders = []
    for first, second in ((west, east), (east, west)):
        rows = interleave(first, second, AV, AGENT)
        scene = check(rows, amap)
        ref = hivt_reference(rows, amap, "train")
        orders.append(ref["lane_ids"])
        by_start = {-119.0: 1, 81.0: 9, 82.0: 17}  # theta = 0, origin = AV at step 19 = BASE + (19, 0)
        seg_ids = [by_start[float(v)] for v in scene.lane_positions[:, 0]]
        assert seg_ids == ref["lane_ids"]
    assert orders[0] != orders[1]  # the test can tell the orders apart


def test_lane_actor_pairs_strictly_inside_radius_and_only_actors_at_19():
    # theta = 0 (AV moves along +x), so the scene frame is a pure translation: exact distances
    amap = ToyMap([lane(5, (19 + 30, 40), (19 + 31, 40)), lane(6, (19 + 50, 0), (19 + 51, 0)),
                   lane(8, (19 + 49.5, 0), (19 + 49.75, 0))])
    gone = track("gone", "OTHERS", range(0, 19), start=(19.0, 0.0), vel=(0.0, 0.0))
    scene = check(interleave(AV, AGENT, gone), amap)
    av = scene.av_index
    pairs = {(int(lane_i), int(a)) for lane_i, a in scene.lane_actor_index.T}
    starts = {tuple(scene.lane_positions[s]): s for s in range(scene.num_lanes)}
    assert (starts[(30.0, 40.0)], av) not in pairs  # exactly 50 m: excluded
    assert (starts[(50.0, 0.0)], av) not in pairs
    assert (starts[(49.5, 0.0)], av) in pairs
    assert scene.track_ids.index("gone") not in {a for _, a in pairs}


@pytest.mark.parametrize("seed", range(12))
def test_random_scenes_match_reference(seed):
    rng = np.random.default_rng(seed)
    check(random_rows(rng, int(rng.integers(0, 25))), random_map(rng), "test" if seed % 4 == 0 else "train")


def test_test_split_has_20_steps_and_no_future():
    rows = [r for r in interleave(AV, AGENT) if r.ts in set(STAMPS[:20])]
    scene = check(rows, split="test")
    assert scene.y is None and len(scene.timestamps) == 20 and scene.padding_mask[:, 20:].all()


def test_raw_from_scene_reframes_identically_and_perturb_touches_history_only():
    rng = np.random.default_rng(3)
    amap = random_map(rng)
    raw = raw_from_rows(random_rows(rng, 15))
    scene = build_scene(raw, amap, "val")
    again = build_scene(raw_from_scene(scene), amap, "val")
    for name in ("positions", "x", "y", "padding_mask", "bos_mask", "rotate_angles", "lane_positions",
                 "lane_actor_index", "lane_actor_vectors", "city_positions"):
        np.testing.assert_array_equal(getattr(again, name), getattr(scene, name), err_msg=name)
    noisy = perturb_history(raw, 0.5, np.random.default_rng(0))
    moved = np.abs(noisy.positions - raw.positions).sum(-1) > 0
    assert not moved[:, 20:].any() and not (moved & ~raw.valid).any()
    assert moved[:, :20][raw.valid[:, :20]].mean() > 0.99
    assert (noisy.valid == raw.valid).all()
    build_scene(noisy, amap, "val").validate()


def test_av_without_20_rows_or_odd_step_count_is_a_user_error():
    rows = interleave(track(AV_TRACK_ID, "AV", range(10)), AGENT)
    with pytest.raises(AdmbenchError, match="1.csv.*AV has 10 rows"):
        build_scene(raw_from_rows(rows), ROAD, "train")
    rows = [r for r in interleave(AV, AGENT) if r.ts in set(STAMPS[:30])]
    with pytest.raises(AdmbenchError, match="1.csv.*30 unique timestamps"):
        build_scene(raw_from_rows(rows), ROAD, "test")


@pytest.mark.realdata
def test_real_scenes_match_reference_and_csv_reader(real_root):
    import tarfile

    from admbench.datasets.argoverse1.csv_reader import read_scenario
    from admbench.maps.hdmap import HDMap

    hd = HDMap(real_root / "map_files")
    checked = 0
    with tarfile.open(real_root / "forecasting_val_mini.tar.gz") as tar:
        for member in tar:
            if not member.name.endswith(".csv"):
                continue
            data = tar.extractfile(member).read()
            rows, city = real_rows(data)
            mine = raw_from_rows(rows, seq_id=int(member.name.rsplit("/", 1)[1][:-4]), city=city)
            amap = RealMap(hd.city(city))
            scene = build_scene(mine, amap, "val")
            assert_matches(scene, hivt_reference(rows, amap, "val"))
            assert scene.num_lanes > 0 and scene.lane_actor_index.shape[1] > 0
            theirs = read_scenario(data, name=member.name, split="val")
            assert theirs.track_ids[:theirs.num_observed] == mine.track_ids[:mine.num_observed]
            for name in ("positions", "valid", "timestamps", "object_types"):
                np.testing.assert_array_equal(getattr(theirs, name)[:mine.num_observed],
                                              getattr(mine, name)[:mine.num_observed], err_msg=name)
            assert (theirs.av_index, theirs.agent_index) == (mine.av_index, mine.agent_index)
            if theirs.rows_at_now is not None:
                np.testing.assert_array_equal(theirs.rows_at_now, mine.rows_at_now)
            checked += 1
            if checked == 3:
                break


@pytest.mark.realdata
@pytest.mark.slow
def test_every_real_scene_is_hivts_bit_for_bit(real_root, hivt_pack):
    """The converter's path (csv_reader -> build_scene on the real maps) against the HiVT
    re-statement on every scene of the pack (609: val 396, test_obs 208, sample 5), every field."""
    from admbench.datasets.argoverse1.csv_reader import read_scenario
    from admbench.maps.hdmap import HDMap

    hd = HDMap(real_root / "map_files")
    counts: dict[str, int] = {}
    differing = []
    for split, name, data, _rows, city, ref in hivt_pack:  # hivt_reference(rows, RealMap(city's map), split)
        scene = build_scene(read_scenario(data, name=name, split=split), hd.city(city), split)
        scene.validate()
        bad = mismatches(scene, ref)
        if bad:
            differing.append(f"{name}: {', '.join(bad)}")
        counts[split] = counts.get(split, 0) + 1
    print(f"bit-identical to HiVT: {sum(counts.values()) - len(differing)} of {sum(counts.values())} scenes {counts}")
    assert counts == {"val": 396, "test": 208, "sample": 5}
    assert differing == []


def test_rotate_angle_kernel_is_hivts_0d_atan2_bit_for_bit():
    from admbench.scene.frames import _atan2_scalar_kernel

    rng = np.random.default_rng(0)
    v = (rng.standard_normal((3000, 2)) * rng.choice([1e-3, 1.0, 30.0], (3000, 1))).astype(np.float32)
    hivt = np.array([torch.atan2(torch.tensor(y), torch.tensor(x)).item() for x, y in v], dtype=np.float32)
    # (on the 2-core AVX-512 dev VM, torch's contiguous atan2 differs from this on 16% of these values,
    # numpy's float32 arctan2 on 40%: why the kernel matters; not asserted, it depends on the CPU)
    assert np.array_equal(_atan2_scalar_kernel(v), hivt)
