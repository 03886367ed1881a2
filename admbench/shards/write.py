"""Write framed scenes held in memory as a complete shard folder (files + manifest.json).

``admbench convert`` is the way from raw data to shards; this is the way from scenes already
framed (random scenes for tests and benchmarks, a subset of a split) to a folder that
:meth:`admbench.shards.shardset.ShardSet.open` accepts: the same layout, file records (size and
sha256) and manifest keys as a conversion writes, so readers need no second, laxer path.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from admbench.core.provenance import provenance
from admbench.scene.contract import RADIUS, Scene
from admbench.shards.manifest import (
    MANIFEST,
    atomic_write_json,
    errors_name,
    file_entry,
    shard_path,
    write_errors,
)
from admbench.shards.shardset import ShardSet


def write_shard_set(root: str | Path, scenes: Mapping[str, Sequence[Scene]], *, radius: float = RADIUS,
                    shard_size: int = 512, formats: Sequence[str] = ("parquet",), row_group_size: int = 1024,
                    mcap_viz: bool = False) -> ShardSet:
    """Write ``scenes`` (split name -> scenes of that split) under ``root`` and open the result.

    ``radius`` is the one the scenes were framed with (recorded, and checked against models).
    Each split is sorted by seq id and cut into shards of ``shard_size`` scenes, as convert does."""
    from admbench.shards.arrow_encode import scenes_dataset
    from admbench.shards.arrow_schema import SCHEMA_VERSIONS
    from admbench.shards.mcap import write_mcap_shard
    from admbench.shards.parquet import write_parquet_shard

    root = Path(root)
    splits: dict[str, Any] = {}
    for split, items in scenes.items():
        ordered = sorted(items, key=lambda s: s.seq_id)
        strays = [s.seq_id for s in ordered if s.split != split]
        if strays:  # inspect --verify would reject the folder
            raise ValueError(f"scenes {strays[:5]} of split {split!r} say they belong to another split")
        records = []
        for index, start in enumerate(range(0, len(ordered), shard_size)):
            part = ordered[start:start + shard_size]
            files = {}
            for fmt in formats:
                path = shard_path(root, split, index, fmt)
                if fmt == "parquet":
                    write_parquet_shard(part, path, row_group_size=row_group_size)
                else:
                    write_mcap_shard(part, path, visualise=mcap_viz)
                files[fmt] = file_entry(root, path)
            records.append({"index": index, "num_scenes": len(part), "seq_ids": [int(s.seq_id) for s in part],
                            "files": files})
        write_errors(root, errors_name(split, None), [])
        splits[split] = {"num_scenes": len(ordered), "num_errors": 0, "errors": errors_name(split, None),
                         "num_shards_planned": len(records), "shards": records}
    options = {"splits": list(scenes), "shard_size": shard_size, "formats": list(formats), "mcap_viz": mcap_viz,
               "on_error": "fail", "radius": float(radius), "row_group_size": row_group_size, "limit": None}
    dataset = scenes_dataset([s for items in scenes.values() for s in items]).name
    atomic_write_json(root / MANIFEST, {"schema_version": SCHEMA_VERSIONS[dataset], "dataset": dataset, **provenance(),
                                        "options": options, "inputs": {"scenes": "in memory"}, "splits": splits})
    return ShardSet.open(root)
