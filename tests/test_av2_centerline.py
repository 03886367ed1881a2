"""Centerlines as av2 computes them: archives without ``centerline`` keys, and ``--centerline av2``,
each equal to av2's ``get_lane_segment_centerline`` on the real maps and their modified copies."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from admbench.convert.convert import ConvertOptions, convert
from admbench.errors import AdmbenchError, OptionError
from admbench.maps.argoverse2_archive import read_av2_map
from admbench.maps.av2_centerline import resample_arcs
from admbench.shards.shardset import ShardSet
from tests.av2_support import real_av2_root, real_cases

CASES = real_cases()


def _without_centerlines(src: Path, dst: Path, keep_every: int = 0) -> Path:
    """A copy of the map archive ``src`` with the lanes' centerline keys removed (all of them, or all
    but every ``keep_every``-th lane)."""
    doc = json.loads(src.read_text())
    for i, lane in enumerate(doc["lane_segments"].values()):
        if not (keep_every and i % keep_every == 0):
            del lane["centerline"]
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text(json.dumps(doc))
    return dst


def _av2_centerlines(path: Path) -> dict[int, np.ndarray]:
    map_api = pytest.importorskip("av2.map.map_api")
    ref = map_api.ArgoverseStaticMap.from_json(path)
    return {lid: ref.get_lane_segment_centerline(lid) for lid in ref.vector_lane_segments}


@pytest.mark.parametrize(("split", "folder"), CASES, ids=[f"{s}-{f.name[:8]}" for s, f in CASES])
def test_av2_option_equals_av2(split: str, folder: Path) -> None:
    path = next(folder.glob("log_map_archive_*.json"))
    ours = read_av2_map(path, centerline="av2")
    ref = _av2_centerlines(path)
    assert sorted(ref) == sorted(ours.lane_ids.tolist())
    for row, lid in enumerate(ours.lane_ids.tolist()):
        np.testing.assert_allclose(ours.centerline(row), ref[lid], rtol=0, atol=1e-6)
    default = read_av2_map(path)
    differs = sum(not np.allclose(default.centerline(r)[:, :2], ours.centerline(r)[:, :2], atol=1e-6)
                  if len(default.centerline(r)) == 10 else True for r in range(default.num_lanes))
    assert differs > 0  # the JSON's centerline stays the default, and is not av2's


@pytest.mark.parametrize(("split", "folder"), CASES, ids=[f"{s}-{f.name[:8]}" for s, f in CASES])
def test_archive_without_centerlines(tmp_path: Path, split: str, folder: Path) -> None:
    src = next(folder.glob("log_map_archive_*.json"))
    bare = _without_centerlines(src, tmp_path / "bare" / src.name)
    ours = read_av2_map(bare)
    ref = _av2_centerlines(bare)  # av2 reads such an archive too
    full = read_av2_map(src)
    for row, lid in enumerate(ours.lane_ids.tolist()):
        np.testing.assert_allclose(ours.centerline(row), ref[lid], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(ours.left_boundary(row), full.left_boundary(row))
    # some lanes with, some without: each lane keeps what it has
    mixed = read_av2_map(_without_centerlines(src, tmp_path / "mixed" / src.name, keep_every=3))
    for row, lid in enumerate(mixed.lane_ids.tolist()):
        want = full.centerline(row) if row % 3 == 0 else ref[lid]
        np.testing.assert_allclose(mixed.centerline(row), want, rtol=0, atol=1e-6)
    # the map counts the lanes it gave av2's centerline for lack of one (what inspect reports)
    lacking = sum(row % 3 != 0 for row in range(mixed.num_lanes))
    assert (full.num_lanes_without_centerline, ours.num_lanes_without_centerline) == (0, ours.num_lanes)
    assert mixed.num_lanes_without_centerline == lacking > 0
    assert read_av2_map(src, centerline="av2").num_lanes_without_centerline == 0  # asked for, not lacking


def test_resample_matches_interp_arc_on_random_polylines() -> None:
    interp = pytest.importorskip("av2.geometry.interpolate")
    rng = np.random.default_rng(7)
    lines = [rng.normal(size=(int(n), 3)).cumsum(axis=0) for n in rng.integers(2, 40, size=50)]
    ptr = np.concatenate([[0], np.cumsum([len(x) for x in lines])])
    ours = resample_arcs(ptr, np.concatenate(lines))
    for got, line in zip(ours, lines):
        np.testing.assert_allclose(got, interp.interp_arc(10, line), rtol=0, atol=1e-9)


def test_repeated_boundary_point_is_one_line(tmp_path: Path) -> None:
    src = next((real_av2_root() / "train").iterdir()).glob("log_map_archive_*.json")
    src = next(src)
    doc = json.loads(src.read_text())
    lane = next(iter(doc["lane_segments"].values()))
    lane["left_lane_boundary"].insert(0, dict(lane["left_lane_boundary"][0]))
    del lane["centerline"]
    path = tmp_path / src.name
    path.write_text(json.dumps(doc))
    with pytest.raises(AdmbenchError, match="repeats a point") as err:
        read_av2_map(path)
    assert str(err.value).startswith(str(path))


def test_convert_option(tmp_path: Path) -> None:
    root = real_av2_root()
    base = ConvertOptions(dataset="av2", progress=False, splits=("val",))
    convert([root], None, tmp_path / "json", base)
    manifest = convert([root], None, tmp_path / "av2", ConvertOptions(**{**base.__dict__, "centerline": "av2"}))
    assert manifest["options"]["centerline"] == "av2"
    assert "centerline" not in json.loads((tmp_path / "json" / "manifest.json").read_text())["options"]
    (a,) = list(ShardSet.open(tmp_path / "json").iter_scenes("val"))
    (b,) = list(ShardSet.open(tmp_path / "av2").iter_scenes("val"))
    assert a.num_actors == b.num_actors and not np.array_equal(a.lane_positions, b.lane_positions)
    with pytest.raises(OptionError, match="centerline"):
        ConvertOptions(centerline="av2").check()
