"""Arrow schema and Parquet shards: exact round trips, layout, refusal of bad files, size on real data."""

from __future__ import annotations

import dataclasses
import tarfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.frames import build_scene
from admbench.shards.arrow_decode import table_to_scenes
from admbench.shards.arrow_encode import scenes_to_table
from admbench.shards.arrow_schema import FLAG_IMPLICIT, SCHEMA, SCHEMA_VERSION
from admbench.shards.parquet import read_parquet_shard, write_parquet_shard
from tests.helpers.maps import ToyMap, lane
from tests.helpers.rows import random_rows, raw_from_rows
from tests.helpers.scenes import assert_same_scene, framed_scenes


@pytest.fixture(scope="module")
def scenes() -> list[Scene]:
    out = framed_scenes(40, split_of=lambda i: "test" if i % 5 == 0 else "val")
    out[1].rows_at_now = None
    # a scene with no lanes (hence no pairs)
    rng = np.random.default_rng(9)
    far = ToyMap([lane(3, (5000, 5000), (5001, 5000))])
    out.append(build_scene(raw_from_rows(random_rows(rng, 3), seq_id=7), far, "train"))
    return out


def test_table_round_trip_is_exact(scenes):
    table = scenes_to_table(scenes)
    assert table.schema.equals(SCHEMA, check_metadata=True) and table.num_rows == len(scenes)
    for a, b in zip(scenes, table_to_scenes(table)):
        assert_same_scene(a, b)


def test_reconstructed_fields_are_not_stored(scenes):
    names = set(SCHEMA.names)
    assert not {"x", "y", "lane_actor_vectors", "lane_vectors"} & names
    table = scenes_to_table(scenes)
    flags = table.column("lane_flags").combine_chunks().flatten().to_numpy()
    assert (flags & FLAG_IMPLICIT).astype(bool).mean() > 0.5  # most vectors follow from the next start
    assert SCHEMA.field("lane_actor_actor").type == pa.binary()


def test_shard_sorted_row_groups_stats_encodings(tmp_path: Path, scenes):
    path = tmp_path / "train" / "train-00000.parquet"
    write_parquet_shard(scenes[::-1], path, row_group_size=8)
    assert sorted(p.name for p in path.parent.iterdir()) == ["train-00000.parquet"]  # no temp left
    pf = pq.ParquetFile(path)
    meta = pf.schema_arrow.metadata
    assert meta[b"admbench.schema_version"] == str(SCHEMA_VERSION).encode() and b"admbench.version" in meta
    md = pf.metadata
    assert md.num_row_groups == -(-len(scenes) // 8)
    ids = pf.read(columns=["seq_id"]).column("seq_id").to_numpy()
    assert np.all(np.diff(ids) > 0)
    col = pf.schema_arrow.get_field_index("seq_id")
    for g in range(md.num_row_groups):
        rg = md.row_group(g)
        assert rg.column(col).statistics.has_min_max
        for c in range(rg.num_columns):
            cc = rg.column(c)
            assert cc.compression == "ZSTD"
            if cc.physical_type in ("FLOAT", "DOUBLE"):
                assert "BYTE_STREAM_SPLIT" in cc.encodings, cc.path_in_schema
    back = read_parquet_shard(path)
    by_id = {s.seq_id: s for s in scenes}
    for b in back:
        assert_same_scene(by_id[b.seq_id], b)


def test_read_by_seq_id_touches_only_needed_row_groups(tmp_path: Path, scenes, monkeypatch):
    path = tmp_path / "s.parquet"
    write_parquet_shard(scenes, path, row_group_size=4)
    ids = sorted(s.seq_id for s in scenes)
    want = [ids[0], ids[13], 123456789]
    seen = []
    orig = pq.ParquetFile.read_row_groups
    monkeypatch.setattr(pq.ParquetFile, "read_row_groups",
                        lambda self, groups, **kw: seen.extend(groups) or orig(self, groups, **kw))
    got = read_parquet_shard(path, want)
    assert [s.seq_id for s in got] == want[:2]
    assert sorted(seen) == [0, 3]


def test_refuses_other_version_corrupt_and_missing(tmp_path: Path, scenes):
    table = scenes_to_table(scenes[:3])
    old = tmp_path / "old.parquet"
    pq.write_table(table.replace_schema_metadata({b"admbench.schema_version": b"0"}), old)
    with pytest.raises(AdmbenchError, match="old.parquet.*schema version 0"):
        read_parquet_shard(old)
    foreign = tmp_path / "foreign.parquet"
    pq.write_table(pa.table({"a": [1]}), foreign)
    with pytest.raises(AdmbenchError, match="foreign.parquet"):
        read_parquet_shard(foreign)
    good = tmp_path / "good.parquet"
    write_parquet_shard(scenes[:3], good)
    data = good.read_bytes()
    broken = tmp_path / "broken.parquet"
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(AdmbenchError, match="broken.parquet"):
        read_parquet_shard(broken)
    garbled = tmp_path / "garbled.parquet"
    garbled.write_bytes(data[:4] + bytes(np.random.default_rng(0).integers(0, 256, len(data) - 12, dtype=np.uint8))
                        + data[-8:])
    with pytest.raises(AdmbenchError, match="garbled.parquet"):
        read_parquet_shard(garbled)
    with pytest.raises(AdmbenchError, match="nothere.parquet"):
        read_parquet_shard(tmp_path / "nothere.parquet")


def test_failed_write_leaves_nothing(tmp_path: Path, scenes):
    bad = dataclasses.replace(scenes[0], positions=scenes[0].positions[:, :10])
    path = tmp_path / "x.parquet"
    with pytest.raises(AdmbenchError):
        write_parquet_shard([scenes[1], bad], path)
    assert list(tmp_path.iterdir()) == []


def real_scenes(root: Path, archive: str, limit: int):
    """Real scenes via the project's CSV reader and HD map, and their CSV byte count."""
    from admbench.datasets.argoverse1.csv_reader import read_scenario
    from admbench.maps.hdmap import HDMap

    hd = HDMap(root / "map_files")
    scenes, csv_bytes = [], 0
    with tarfile.open(root / archive) as tar:
        for member in tar:
            if not member.name.endswith(".csv"):
                continue
            data = tar.extractfile(member).read()
            csv_bytes += len(data)
            split = "test" if "test" in archive else "val"
            raw = read_scenario(data, name=f"{archive}!{member.name}", split=split)
            scenes.append(build_scene(raw, hd, split))
            if len(scenes) == limit:
                break
    return scenes, csv_bytes


@pytest.mark.realdata
@pytest.mark.parametrize("archive,limit", [("forecasting_val_mini.tar.gz", 120), ("forecasting_test_mini.tar.gz", 208)])
def test_real_shard_is_under_half_the_csv_bytes(real_root: Path, tmp_path: Path, archive: str, limit: int):
    scenes, csv_bytes = real_scenes(real_root, archive, limit)
    path = tmp_path / "val.parquet"
    write_parquet_shard(scenes, path)
    assert path.stat().st_size <= 0.5 * csv_bytes
    back = {s.seq_id: s for s in read_parquet_shard(path)}
    for s in scenes[:20]:
        assert_same_scene(s, back[s.seq_id])
