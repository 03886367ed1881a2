"""``admbench inspect <shard dir>``: what a converted directory holds, whether it is intact, one scene.

The summary needs only the manifest and one small column per Parquet shard (``city``), so it is
instant on any size; ``verify`` re-reads every byte (sha256 against the manifest) and decodes
every file completely (each scene validated against the scene contract, seq ids against the
manifest), which is what a user wants before training on shards copied from elsewhere. Both go
through :class:`admbench.shards.shardset.ShardSet`, so a folder ``inspect`` rejects is rejected
by every command, and every failure is one line (exit 2), never a traceback.
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.shards.errors import ShardCorrupt
from admbench.shards.shardset import ShardSet, SplitInfo


def _cities(info: SplitInfo) -> Counter:
    """City counts of a split, from the Parquet ``city`` column or the MCAP per-scene metadata.

    The summary reads only this small column (or the MCAP summary section), not every byte, so it
    is not verified by sha256 (``--verify`` is); a file it cannot read is reported as corrupt."""
    counts: Counter = Counter()
    for shard in info.shards:
        fmt = "parquet" if "parquet" in shard.files else "mcap"
        path = shard.files[fmt].path
        try:
            if fmt == "parquet":
                import pyarrow.parquet as pq

                counts.update(pq.read_table(path, columns=["city"]).column("city").to_pylist())
            else:
                from mcap.reader import make_reader

                from admbench.shards.mcap_schema import METADATA_NAME

                with open(path, "rb") as f:
                    counts.update(m.metadata["city"] for m in make_reader(f).iter_metadata()
                                  if m.name == METADATA_NAME)
        except Exception as exc:  # whatever a reader raises on a damaged file, the file is what is wrong
            raise ShardCorrupt(f"unreadable {fmt} shard ({type(exc).__name__}: {exc})", path) from exc
    return counts


def _format_array(name: str, value: Any) -> str:
    if value is None:
        return f"  {name:<20} None"
    if isinstance(value, np.ndarray):
        flat = value.reshape(-1)[:6]
        vals = np.array2string(flat, separator=", ", max_line_width=200,
                               formatter={"float_kind": lambda v: f"{v:.10g}"})
        more = " ..." if value.size > 6 else ""
        return f"  {name:<20} {str(value.dtype):<8} {str(list(value.shape)):<14} {vals}{more}"
    if isinstance(value, list):
        return f"  {name:<20} list[{len(value)}]  {value[:3]}{' ...' if len(value) > 3 else ''}"
    return f"  {name:<20} {value!r}"


def describe_scene(scene: Scene, where: str) -> str:
    from dataclasses import fields

    lines = [f"scene {scene.seq_id} ({scene.split}, {scene.city}) from {where}: {scene.num_actors} actors, "
             f"{len(scene.timestamps)} timestamps, {scene.num_lanes} lane segments, "
             f"{scene.lane_actor_index.shape[1]} lane-actor pairs"]
    lines += [_format_array(f.name, getattr(scene, f.name)) for f in fields(scene)]
    return "\n".join(lines)


def inspect_shards(path: Path, verify: bool = False, scene: int | None = None) -> str:
    """The text ``admbench inspect`` prints for a shard directory (one holding manifest.json)."""
    shards = ShardSet.open(path)
    root, manifest = shards.root, shards.manifest
    if verify or scene is not None:
        shards.require_readable()
    if verify:  # before the summary, whose own reads would stop at the first damaged file
        checked, problems = shards.verify()
        if problems:
            more = f"; and {len(problems) - 5} more" if len(problems) > 5 else ""
            raise ShardCorrupt(f"{len(problems)} of {checked} shard files failed verification: "
                               + "; ".join(problems[:5]) + more)
    out = [f"{root}: admbench shards ({shards.options.dataset}), schema {shards.schema_version}, written by "
           f"admbench {manifest.get('admbench_version')} ({manifest.get('git_revision')})",
           "options: " + ", ".join(f"{k}={v}" for k, v in shards.options.raw.items())]
    header = f"{'split':<8}{'scenes':>8}{'rejected':>10}{'shards':>8}  {'cities':<22}"
    formats = list(shards.options.formats)
    header += "".join(f"{fmt + ' MB':>12}{'B/scene':>10}" for fmt in formats)
    out.append(header)
    totals = Counter()
    for name, info in shards.splits.items():
        cities = _cities(info)
        row = (f"{name:<8}{info.num_scenes:>8}{info.num_errors:>10}{len(info.shards):>8}  "
               f"{', '.join(f'{c} {n}' for c, n in sorted(cities.items())):<22}")
        for fmt in formats:
            nbytes = sum(s.files[fmt].nbytes for s in info.shards if fmt in s.files)
            totals[fmt] += nbytes
            per = nbytes / info.num_scenes if info.num_scenes else 0
            row += f"{nbytes / 1e6:>12.2f}{per:>10.0f}"
        out.append(row)
        totals["scenes"] += info.num_scenes
    out.append(f"total: {totals['scenes']} scenes, " + ", ".join(f"{f} {totals[f] / 1e6:.2f} MB" for f in formats))
    if verify:
        out.append(f"verify: {checked} files OK (size, sha256, every scene decoded and validated)")
    if scene is not None:
        found = []
        for info in shards.splits.values():
            for shard in info.shards:
                if scene in shard.seq_ids:
                    fmt = "parquet" if "parquet" in shard.files else next(iter(shard.files))
                    found += [describe_scene(s, shard.files[fmt].name)
                              for s in shards.read_scenes(shard, fmt, [scene])]
        if not found:
            raise AdmbenchError(f"no scene with seq id {scene} in the manifest", root)
        out += found
    return "\n".join(out)
