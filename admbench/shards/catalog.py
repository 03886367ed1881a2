"""Deprecated: the old catalogue functions, now thin calls of :class:`admbench.shards.shardset.ShardSet`.

Kept only so that branches written against them keep working (strictly: every call opens and
checks the manifest); new code calls ``ShardSet.open(dir)`` and its methods. Delete this module
when nothing imports it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from admbench.scene.contract import Scene
from admbench.shards.shardset import ShardSet


def manifest_seq_ids(shards: str | Path, split: str) -> list[int]:
    return ShardSet.open(shards).seq_ids(split)


def iter_shard_scenes(shards: str | Path, split: str) -> Iterator[Scene]:
    return ShardSet.open(shards).iter_scenes(split)


def split_size(shards: str | Path, split: str) -> int:
    return ShardSet.open(shards).num_scenes(split)
