"""What a shard folder holds per split: sequence ids, scene counts, scenes (temporary home; see ShardSet)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from admbench.scene.contract import Scene


def manifest_seq_ids(shards: str | Path, split: str) -> list[int]:
    """Every sequence id of ``split`` (what a submission must cover): from the manifest when it lists
    them, else read from the shards."""
    from admbench.scene.splits import canonical_split

    manifest = Path(shards) / "manifest.json"
    if manifest.is_file():
        try:
            info = json.loads(manifest.read_text())
            records = info["splits"][canonical_split(split)]["shards"]
            return [int(i) for rec in records for i in rec["seq_ids"]]
        except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError):
            pass
    return [s.seq_id for s in iter_shard_scenes(shards, split)]


def iter_shard_scenes(shards: str | Path, split: str) -> Iterator[Scene]:
    """Validated scenes of ``shards/<split>``, one shard at a time (memory stays one shard's worth)."""
    from admbench.data.reader import split_shards
    from admbench.shards.parquet import read_parquet_shard

    for path in split_shards(shards, split):
        yield from read_parquet_shard(path)  # validated by the reader


def split_size(shards: str | Path, split: str) -> int | None:
    try:
        from admbench.scene.splits import canonical_split

        info = json.loads((Path(shards) / "manifest.json").read_text())
        return int(info["splits"][canonical_split(split)]["num_scenes"])
    except (OSError, KeyError, ValueError, TypeError):
        return None
