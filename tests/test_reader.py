"""Shard reader: manifest / glob discovery, load_scenes, and SceneLoader batches == collate()."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import pytest
import torch

from admbench.data.batch import Batch, collate
from admbench.data.reader import SceneLoader, load_scenes, split_shards
from admbench.errors import AdmbenchError
from admbench.shards.arrow_schema import SCHEMA_VERSION
from admbench.shards.parquet import write_parquet_shard
from tests.helpers.scenes import assert_same_scene, framed_scenes

SHARD_SIZES = (13, 9, 11)


def write_split(root: Path, split: str, scenes, sizes, manifest: bool = True) -> None:
    entries, start = [], 0
    for k, size in enumerate(sizes):
        name = f"{split}/{split}-{k:05d}.parquet"
        part = scenes[start:start + size]
        start += size
        write_parquet_shard(part, root / name, row_group_size=4)
        entries.append({"index": k, "num_scenes": size, "seq_ids": sorted(s.seq_id for s in part),
                        "files": {"parquet": {"name": name, "bytes": (root / name).stat().st_size, "sha256": ""}}})
    if manifest:
        path = root / "manifest.json"
        doc = json.loads(path.read_text()) if path.exists() else {"schema_version": SCHEMA_VERSION, "splits": {}}
        doc["splits"][split] = {"num_scenes": len(scenes), "num_errors": 0, "errors": f"{split}/errors.jsonl",
                                "shards": entries}
        path.write_text(json.dumps(doc))


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> tuple[Path, list]:
    root = tmp_path_factory.mktemp("shards")
    train = framed_scenes(sum(SHARD_SIZES), seed=1)
    # shards hold sorted seq ids; keep the scene list in shard order for reference
    start, ordered = 0, []
    for size in SHARD_SIZES:
        ordered += sorted(train[start:start + size], key=lambda s: s.seq_id)
        start += size
    write_split(root, "train", train, SHARD_SIZES)
    write_split(root, "test", framed_scenes(7, seed=2, split_of=lambda i: "test"), (7,))
    return root, ordered


def assert_batch_equal(a: Batch, b: Batch) -> None:
    for f in fields(Batch):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if torch.is_tensor(x) or torch.is_tensor(y):
            assert torch.is_tensor(x) and torch.is_tensor(y), f.name
            assert x.dtype == y.dtype and x.shape == y.shape and torch.equal(x, y), f.name
        else:
            assert x == y, f.name


def test_manifest_and_glob_discovery(shards, tmp_path: Path):
    root, _ = shards
    assert [p.name for p in split_shards(root, "train")] == [f"train-{k:05d}.parquet" for k in range(3)]
    assert split_shards(root, "test_obs") == split_shards(root, "test")
    with pytest.raises(AdmbenchError, match="manifest.json.*no split 'val'"):
        split_shards(root, "val")
    write_split(tmp_path, "val", framed_scenes(5, seed=4), (2, 3), manifest=False)
    assert len(split_shards(tmp_path, "val")) == 2
    with pytest.raises(AdmbenchError, match="no manifest.json"):
        split_shards(tmp_path, "train")


def test_load_scenes_all_and_by_seq_id(shards):
    root, ordered = shards
    got = load_scenes(root, "train")
    assert [s.seq_id for s in got] == [s.seq_id for s in ordered]
    for a, b in zip(ordered, got):
        assert_same_scene(a, b)
    pick = [ordered[20].seq_id, ordered[2].seq_id]
    assert sorted(s.seq_id for s in load_scenes(root, "train", pick)) == sorted(pick)
    with pytest.raises(AdmbenchError, match="seq ids not in split"):
        load_scenes(root, "train", [1])


@pytest.mark.parametrize("cache", [True, False])
def test_unshuffled_batches_equal_collate(shards, cache):
    root, ordered = shards
    loader = SceneLoader(root, "train", batch_size=5, cache=cache)
    batches = list(loader)
    assert len(batches) == len(loader) == -(-len(ordered) // 5)
    for k, batch in enumerate(batches):  # batch 2 straddles the first shard boundary
        assert_batch_equal(batch, collate(ordered[5 * k:5 * k + 5]))


def test_test_split_batches_have_no_future(shards):
    root, _ = shards
    batch = next(iter(SceneLoader(root, "test", batch_size=4)))
    assert batch.y is None and batch.num_scenes == 4


@pytest.mark.parametrize("cache", [True, False])
def test_shuffle_is_epoch_seeded_and_complete(shards, cache):
    root, ordered = shards
    by_id = {s.seq_id: s for s in ordered}
    loader = SceneLoader(root, "train", batch_size=6, shuffle=True, seed=3, cache=cache)

    def epoch(e):
        loader.set_epoch(e)
        out = []
        for batch in loader:
            ids = batch.seq_id.tolist()
            assert_batch_equal(batch, collate([by_id[i] for i in ids]))
            out += ids
        return out

    e0, e0_again, e1 = epoch(0), epoch(0), epoch(1)
    assert e0 == e0_again and e0 != e1
    assert sorted(e0) == sorted(by_id) == sorted(e1)
    assert e0 != [s.seq_id for s in ordered]
    if cache:  # a full permutation mixes shards within the first batch
        first = set(e0[:6])
        homes = {k for k, start in enumerate((0, 13, 22)) for s in ordered[start:start + SHARD_SIZES[k]]
                 if s.seq_id in first}
        assert len(homes) > 1


@pytest.mark.parametrize("cache", [True, False])
def test_ranks_are_disjoint_and_equal(shards, cache):
    root, ordered = shards
    world = 4
    seen = []
    for rank in range(world):
        loader = SceneLoader(root, "train", batch_size=3, shuffle=True, seed=5, rank=rank, world_size=world,
                             cache=cache)
        loader.set_epoch(2)
        ids = [i for b in loader for i in b.seq_id.tolist()]
        assert len(ids) == loader.num_scenes == len(ordered) // world
        seen.append(set(ids))
    assert all(not (seen[i] & seen[j]) for i in range(world) for j in range(i + 1, world))
    assert len(set().union(*seen)) == len(ordered) - len(ordered) % world


def test_drop_last(shards):
    root, ordered = shards
    loader = SceneLoader(root, "train", batch_size=5, drop_last=True)
    sizes = [b.num_scenes for b in loader]
    assert sizes == [5] * (len(ordered) // 5) == [5] * len(loader)


def test_corrupt_listed_shard_is_a_user_error(shards, tmp_path: Path):
    root, _ = shards
    write_split(tmp_path, "train", framed_scenes(4, seed=6), (4,))
    shard = tmp_path / "train" / "train-00000.parquet"
    data = shard.read_bytes()
    shard.write_bytes(data[:100] + bytes(len(data) - 108) + data[-8:])
    with pytest.raises(AdmbenchError, match="train-00000.parquet"):
        list(SceneLoader(tmp_path, "train", batch_size=2))
    (tmp_path / "train" / "train-00000.parquet").unlink()
    with pytest.raises(AdmbenchError, match="missing"):
        SceneLoader(tmp_path, "train", batch_size=2)


def test_bench_loader_command(shards, tmp_path: Path):
    from click.testing import CliRunner

    from admbench.bench.loader import command

    root, ordered = shards
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(command, ["--shards", str(root), "--batch-size", "8", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "floor: pyarrow read_table" in result.output and "cached, later epoch" in result.output
    report = json.loads(out.read_text())
    assert report["num_scenes"] == len(ordered) and report["peak_rss_mb"] > 0 and "cpu" in report["machine"]
    assert all(r["scenes"] == len(ordered) for r in report["results"].values())
