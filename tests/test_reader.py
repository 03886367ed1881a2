"""Shard reader: manifest discovery, split aliases, load_scenes, and SceneLoader batches == collate()."""

from __future__ import annotations

import json
import shutil
from dataclasses import fields
from pathlib import Path

import pytest
import torch

from admbench.data.batch import Batch, collate
from admbench.data.reader import SceneLoader
from admbench.errors import AdmbenchError
from admbench.shards.errors import ShardCorrupt, ShardMissing, UnknownSplit
from admbench.shards.shardset import ShardSet
from admbench.shards.write import write_shard_set
from tests.helpers.scenes import assert_same_scene, framed_scenes

SHARD_SIZE = 13
SHARD_SIZES = (13, 13, 7)  # 33 train scenes cut as convert cuts them


@pytest.fixture(scope="module")
def shards(tmp_path_factory) -> tuple[Path, list]:
    root = tmp_path_factory.mktemp("shards")
    train = framed_scenes(sum(SHARD_SIZES), seed=1)
    write_shard_set(root, {"train": train, "test": framed_scenes(7, seed=2, split_of=lambda i: "test")},
                    radius=50.0, shard_size=SHARD_SIZE, row_group_size=4)
    # shards hold the split sorted by seq id
    return root, sorted(train, key=lambda s: s.seq_id)


def assert_batch_equal(a: Batch, b: Batch) -> None:
    for f in fields(Batch):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if torch.is_tensor(x) or torch.is_tensor(y):
            assert torch.is_tensor(x) and torch.is_tensor(y), f.name
            assert x.dtype == y.dtype and x.shape == y.shape and torch.equal(x, y), f.name
        else:
            assert x == y, f.name


def test_manifest_discovery_and_aliases(shards, tmp_path: Path):
    root, _ = shards
    opened = ShardSet.open(root)
    assert [p.name for p in opened.paths("train")] == [f"train-{k:05d}.parquet" for k in range(3)]
    assert opened.paths("test_obs") == opened.paths("test")
    assert SceneLoader(root, "test_obs", batch_size=2).split == "test"
    with pytest.raises(UnknownSplit, match="manifest.json.*no split 'val'"):
        SceneLoader(root, "val", batch_size=2)
    # shards without a manifest are not read by globbing: there is no way to tell them complete
    (tmp_path / "val").mkdir()
    shutil.copy(opened.paths("train")[0], tmp_path / "val" / "val-00000.parquet")
    with pytest.raises(AdmbenchError, match="no manifest.json"):
        SceneLoader(tmp_path, "val", batch_size=2)


def test_load_scenes_all_and_by_seq_id(shards):
    root, ordered = shards
    opened = ShardSet.open(root)
    got = opened.load_scenes("train")
    assert [s.seq_id for s in got] == [s.seq_id for s in ordered]
    for a, b in zip(ordered, got):
        assert_same_scene(a, b)
    pick = [ordered[20].seq_id, ordered[2].seq_id]
    assert sorted(s.seq_id for s in opened.load_scenes("train", pick)) == sorted(pick)
    with pytest.raises(AdmbenchError, match="seq ids not in split"):
        opened.load_scenes("train", [1])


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
        homes = {k for k, start in enumerate((0, 13, 26)) for s in ordered[start:start + SHARD_SIZES[k]]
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
    write_shard_set(tmp_path, {"train": framed_scenes(4, seed=6)}, radius=50.0)
    shard = tmp_path / "train" / "train-00000.parquet"
    data = shard.read_bytes()
    shard.write_bytes(data[:100] + bytes(len(data) - 108) + data[-8:])
    with pytest.raises(ShardCorrupt, match="train-00000.parquet: sha256 differs"):
        list(SceneLoader(tmp_path, "train", batch_size=2))
    shard.unlink()
    with pytest.raises(ShardMissing, match="train-00000.parquet: listed in .* but missing"):
        SceneLoader(tmp_path, "train", batch_size=2)


def test_bench_loader_command(shards, tmp_path: Path):
    from click.testing import CliRunner

    from admbench.bench.loader import command

    root, ordered = shards
    out = tmp_path / "bench.json"
    result = CliRunner().invoke(command, ["--shards", str(root), "--batch-size", "8", "--json", str(out)])
    assert result.exit_code == 0, result.output
    assert "floor: pyarrow read_table" in result.output and "cached, later epoch" in result.output
    assert "shard check (size + sha256, first read in a process; interleaved)" in result.output
    report = json.loads(out.read_text())
    assert report["num_scenes"] == len(ordered) and report["peak_rss_mb"] > 0 and "cpu" in report["machine"]
    assert all(r["scenes"] == len(ordered) for r in report["results"].values())
