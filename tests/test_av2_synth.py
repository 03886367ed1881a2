"""``admbench synth --format av2``: deterministic AV2 scenario folders that the AV2 readers (ours and
the official av2 package) accept, with futures that fork at intersections."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from admbench.datasets.argoverse2.layout import split_folders
from admbench.datasets.argoverse2.load import load_scenario_folder
from admbench.datasets.argoverse2.scenario import read_av2_scenario
from admbench.datasets.synth import write_synthetic_root
from admbench.datasets.synth.routes import AV2_ROUTES, route_library
from admbench.datasets.synth.traffic import simulate_batch
from admbench.errors import AdmbenchError
from admbench.maps.argoverse2_archive import read_av2_map
from admbench.scene.contract import TRACK_CATEGORIES
from admbench.scene.frames import build_scene
from admbench.scene.spec import ARGOVERSE2


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("av2synth") / "root"
    write_synthetic_root(out, 24, seed=5, fmt="av2")
    return out


def _digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


@pytest.mark.slow
def test_layout_and_determinism(root: Path, tmp_path: Path) -> None:
    assert sorted(p.name for p in root.iterdir()) == ["test", "train", "val"]
    counts = {s: len(split_folders(root, s)) for s in ("train", "val", "test")}
    assert sum(counts.values()) == 24 and min(counts.values()) >= 1
    again = tmp_path / "again"
    write_synthetic_root(again, 24, seed=5, fmt="av2", workers=2)
    assert _digest(again) == _digest(root)
    other = tmp_path / "other"
    write_synthetic_root(other, 24, seed=6, fmt="av2")
    assert _digest(other) != _digest(root)
    with pytest.raises(AdmbenchError, match="unknown synth format"):
        write_synthetic_root(tmp_path / "x", 3, fmt="av3")


def test_scenarios_read_and_frame(root: Path) -> None:
    for split in ("train", "val", "test"):
        for files in split_folders(root, split):
            s = read_av2_scenario(files.scenario, split=split)
            assert s.positions.shape[1] == (50 if split == "test" else 110)
            assert s.city in ("pittsburgh", "miami") and s.track_ids[s.av_index] == "AV"
            assert s.categories[s.focal_index] == TRACK_CATEGORIES.index("focal") and s.valid[s.focal_index].all()
            assert (s.observed == (s.valid & (np.arange(s.valid.shape[1]) < 50))).all()
            # velocities are consistent with the motion (noise-free tracks, 0.1 s steps)
            step = np.diff(s.positions[s.focal_index], axis=0) / 0.1
            mid = 0.5 * (s.velocities[s.focal_index, 1:] + s.velocities[s.focal_index, :-1])
            assert np.median(np.linalg.norm(step - mid, axis=-1)) < 1.5
            m = read_av2_map(files.map, scenario_id=files.scenario_id)
            assert m.num_lanes > 0
            raw, amap = load_scenario_folder(files.scenario.parent, split)
            scene = build_scene(raw, amap, split)
            scene.validate()
            assert scene.num_lanes > 0 and scene.lane_actor_index.shape[1] > 0


def test_official_loaders_accept_them(root: Path) -> None:
    ser = pytest.importorskip("av2.datasets.motion_forecasting.scenario_serialization")
    map_api = pytest.importorskip("av2.map.map_api")
    for split in ("train", "test"):
        files = split_folders(root, split)[0]
        ref = ser.load_argoverse_scenario_parquet(files.scenario)
        ours = read_av2_scenario(files.scenario, split=split)
        assert ref.scenario_id == ours.scenario_id and ref.focal_track_id == ours.track_ids[ours.focal_index]
        assert sorted(t.track_id for t in ref.tracks) == sorted(ours.track_ids)
        static = map_api.ArgoverseStaticMap.from_json(files.map)
        assert list(static.vector_lane_segments) == list(read_av2_map(files.map).lane_ids)


def test_focal_futures_fork_on_the_av2_axis() -> None:
    lib = route_library("PIT", **AV2_ROUTES)
    batch = simulate_batch(lib, np.random.default_rng(3), 200, num_steps=ARGOVERSE2.num_steps,
                           present=ARGOVERSE2.now, uniform_time=True)
    assert batch.positions.shape[1] == 110
    np.testing.assert_allclose(np.diff(batch.timestamps, axis=1), 0.1, atol=1e-6)
    assert 0.4 < batch.agent_fork.mean() <= 1.0
    agent = batch.agent
    # the focal track moves along its route over the whole 11 s, history included (no clamping)
    arc = batch.arc[agent]
    assert (arc[:, 0] > 0).all() and (arc[:, -1] < (lib.xy.shape[1] - 1) * 0.5).all()


def test_focal_gaps_convert_by_default(root: Path, tmp_path: Path) -> None:
    """``--focal-gaps``: that share of focal tracks miss steps (never step 49); the rest of the files are
    those of a run without gaps, and the whole root converts with the default flags."""
    from admbench.convert.convert import ConvertOptions, convert

    gapped = tmp_path / "gapped"
    summary = write_synthetic_root(gapped, 24, seed=5, fmt="av2", focal_gaps=0.5)
    assert 4 <= summary["focal_gaps"] <= 20 and summary["rows"] < write_synthetic_root(
        tmp_path / "plain", 24, seed=5, fmt="av2")["rows"]
    seen = 0
    for split in ("train", "val"):
        for files in split_folders(gapped, split):
            s = read_av2_scenario(files.scenario, split=split)
            ref = read_av2_scenario(root / split / files.scenario_id / files.scenario.name, split=split)
            f = s.focal_index
            assert s.valid[f, ARGOVERSE2.now]
            if not s.valid[f].all():
                seen += 1
                np.testing.assert_array_equal(s.positions[f][s.valid[f]], ref.positions[f][s.valid[f]])
            others = np.arange(s.num_tracks) != f
            np.testing.assert_array_equal(s.valid[others], ref.valid[others])
    assert seen >= 2
    manifest = convert([gapped], None, tmp_path / "out", ConvertOptions(dataset="av2", progress=False))
    assert sum(v["num_scenes"] for v in manifest["splits"].values()) == 24
    with pytest.raises(AdmbenchError, match="Argoverse 2 format only"):
        write_synthetic_root(tmp_path / "x", 3, focal_gaps=0.1)
