"""AV2 scenes through convert, Parquet and MCAP shards; dataset and version checks; AV1 layout unchanged."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from admbench.convert.convert import ConvertOptions, convert
from admbench.datasets.argoverse2.load import load_scenario_folder
from admbench.errors import AdmbenchError
from admbench.scene.frames import build_scene
from admbench.scene.spec import ARGOVERSE1, ARGOVERSE2
from admbench.shards import arrow_schema as schema
from admbench.shards.arrow_decode import decode_table
from admbench.shards.arrow_encode import scenes_to_table
from admbench.shards.mcap import read_mcap_scenes, write_mcap_shard
from admbench.shards.mcap_schema import message_class_from_schema, scene_schema_data
from admbench.shards.parquet import read_parquet_shard, write_parquet_shard
from tests.av2_support import real_av2_root, real_cases

AV2 = ConvertOptions(dataset="av2", progress=False)


def _real_scenes() -> list:
    real_av2_root()
    scenes = []
    for split, folder in real_cases():
        raw, amap = load_scenario_folder(folder, split)
        scenes.append(build_scene(raw, amap, split))
    return scenes


def _assert_same(a, b) -> None:
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and np.array_equal(va, vb), f.name
        else:
            assert va == vb, f.name


def test_convert_real_av2_root(tmp_path: Path) -> None:
    root = real_av2_root()
    manifest = convert([root], None, tmp_path / "out", AV2)
    assert manifest["dataset"] == "argoverse2" and manifest["schema_version"] == schema.AV2_SCHEMA_VERSION
    assert manifest["options"]["dataset"] == "argoverse2"
    assert {s: v["num_scenes"] for s, v in manifest["splits"].items()} == {"train": 1, "val": 1, "test": 1,
                                                                           "sample": 1}
    expected = {s.scenario_id: s for s in _real_scenes()}
    raw_bytes = sum(p.stat().st_size for p in root.glob("*/*/*") if p.suffix in (".parquet", ".json"))
    parquet_bytes = 0
    for split, info in manifest["splits"].items():
        (shard,) = info["shards"]
        path = tmp_path / "out" / shard["files"]["parquet"]["name"]
        parquet_bytes += path.stat().st_size
        meta = pq.ParquetFile(path).schema_arrow.metadata
        assert meta[schema.DATASET_KEY] == b"argoverse2" and meta[schema.VERSION_KEY] == b"5"
        (scene,) = read_parquet_shard(path)
        _assert_same(scene, expected[scene.scenario_id])
        assert scene.split == split and scene.positions.shape[1] == 110
        (again,) = read_mcap_scenes(tmp_path / "out" / shard["files"]["mcap"]["name"])
        _assert_same(again, expected[scene.scenario_id])
    assert parquet_bytes <= 0.5 * raw_bytes


def test_convert_refuses_maps_and_skips_bad_folders(tmp_path: Path) -> None:
    root = real_av2_root()
    with pytest.raises(AdmbenchError, match="carry their own maps"):
        convert([root], root, tmp_path / "o1", AV2)
    copy = tmp_path / "av2"
    shutil.copytree(root / "train", copy / "train")
    (folder,) = list((copy / "train").iterdir())
    (folder / f"log_map_archive_{folder.name}.json").write_text("{broken")
    with pytest.raises(AdmbenchError, match="not valid JSON"):
        convert([copy], None, tmp_path / "o2", AV2)
    manifest = convert([copy], None, tmp_path / "o3", ConvertOptions(dataset="av2", on_error="skip"))
    assert manifest["splits"]["train"]["num_errors"] == 1


def test_readers_refuse_a_dataset_or_version_mismatch(tmp_path: Path) -> None:
    scenes = [s for s in _real_scenes() if s.split != "test"]
    table = scenes_to_table(scenes)
    with pytest.raises(AdmbenchError, match="holds argoverse2 scenes, but argoverse1 scenes were asked for"):
        decode_table(table, "t", dataset="av1")
    assert decode_table(table, "t", dataset="av2").positions.shape[1] == 110
    # an AV2 file that claims the AV1 version (or no dataset key) is refused
    meta = dict(table.schema.metadata)
    meta[schema.VERSION_KEY] = b"4"
    with pytest.raises(AdmbenchError, match="reads version 5 for argoverse2 shards"):
        schema.check_schema(table.schema.with_metadata(meta), "t")
    del meta[schema.DATASET_KEY]
    with pytest.raises(AdmbenchError, match="not in the scene schema"):
        schema.check_schema(table.schema.with_metadata(meta), "t")
    meta[schema.DATASET_KEY] = b"argoverse7"
    with pytest.raises(AdmbenchError, match="unknown dataset 'argoverse7'"):
        schema.check_schema(table.schema.with_metadata(meta), "t")
    mixed = dataclasses.replace(scenes[0], dataset="argoverse1")
    with pytest.raises(AdmbenchError, match="several datasets"):
        scenes_to_table([mixed, scenes[1]])
    path = tmp_path / "s.parquet"
    write_parquet_shard(scenes, path)
    assert {s.scenario_id for s in read_parquet_shard(path)} == {s.scenario_id for s in scenes}


def test_av1_layout_is_unchanged() -> None:
    """AV1 shards keep version 4, no dataset key, the old shapes and the version-1 MCAP descriptor."""
    assert schema.schema_for(ARGOVERSE1) is schema.SCHEMA and schema.SCHEMA_VERSION == 4
    assert schema.DATASET_KEY not in schema.SCHEMA.metadata
    assert schema.SCHEMA.field("positions").metadata[b"shape"] == b"N,50,2"
    assert schema.SCHEMA.field("bos_mask").metadata[b"shape"] == b"N,20"
    av2 = schema.schema_for(ARGOVERSE2)
    assert av2.field("positions").metadata[b"shape"] == b"N,110,2"
    assert av2.field("bos_mask").metadata[b"shape"] == b"N,50"
    assert av2.names[: len(schema.SCHEMA.names)] == schema.SCHEMA.names
    v1 = message_class_from_schema(scene_schema_data()).DESCRIPTOR
    v2 = message_class_from_schema(scene_schema_data(True)).DESCRIPTOR
    assert "dataset" not in v1.fields_by_name and "categories" in v2.fields_by_name
    assert all(v2.fields_by_name[f.name].number == f.number for f in v1.fields)


def test_mcap_av2_opens_as_foxglove(tmp_path: Path) -> None:
    scenes = _real_scenes()
    path = tmp_path / "s.mcap"
    write_mcap_shard(scenes, path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        updates = [m for _, ch, m in reader.iter_messages(topics=["/scene/actors"])]
        meta = [r.metadata for r in reader.iter_metadata()]
    steps = sum(len(s.timestamps) for s in scenes)
    assert len(updates) == steps + len(scenes)  # one update per timestamp + the tracks
    for m in updates[:3]:
        SceneUpdate.FromString(m.data)
    assert [d["scenario_id"] for d in meta] == [s.scenario_id for s in scenes]
    assert all(d["dataset"] == "argoverse2" for d in meta)


def test_loader_batches_on_the_av2_axis(tmp_path: Path) -> None:
    from admbench.data.reader import SceneLoader

    convert([real_av2_root()], None, tmp_path / "out", ConvertOptions(dataset="av2", splits=("train", "val"), progress=False))
    batch = next(iter(SceneLoader(tmp_path / "out", "val", batch_size=1)))
    assert batch.x.shape[1:] == (50, 2) and batch.y.shape[1:] == (60, 2) and batch.positions.shape[1] == 110
    (scene,) = read_parquet_shard(next((tmp_path / "out" / "val").glob("*.parquet")))
    np.testing.assert_array_equal(batch.lane_actor_vectors.numpy(), scene.lane_actor_vectors)
    assert json.loads((tmp_path / "out" / "manifest.json").read_text())["dataset"] == "argoverse2"
