"""Writing what a conversion made: one shard's files and sidecar, and the run's manifest with the
on-disk format versions it was written under."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from admbench.convert.options import ConvertOptions, ShardTask
from admbench.convert.scenes import convert_files
from admbench.core.atomic import make_dirs
from admbench.core.provenance import provenance
from admbench.shards.manifest import (
    atomic_write_json,
    errors_name,
    file_entry,
    manifest_name,
    shard_path,
    sidecar_path,
    write_errors,
)


def _schema_version(dataset: str = "argoverse1") -> Any:
    from admbench.shards.arrow_schema import SCHEMA_VERSIONS

    return SCHEMA_VERSIONS[dataset]


def _versions(dataset: str = "argoverse1") -> dict[str, Any]:
    """The on-disk format versions: shards written under other versions are not resumed."""
    from admbench.shards.mcap_schema import message_version

    return {"parquet_schema_version": _schema_version(dataset), "mcap_scene_version": message_version(dataset)}


def convert_shard(task: ShardTask, out: Path, options: ConvertOptions, hdmap: Any = None) -> dict[str, Any]:
    """Convert one shard's files and write its shard files + sidecar; return the sidecar record."""
    scenes, errors = convert_files(task, options, hdmap)
    return write_shard(task, scenes, errors, out, options)



def write_shard(task: ShardTask, scenes: list[Any], errors: list[dict], out: Path,
                options: ConvertOptions) -> dict[str, Any]:
    """Write one shard's files and its sidecar from its converted scenes; return the sidecar record."""
    record: dict[str, Any] = {"split": task.split, "index": task.index, "num_scenes": len(scenes),
                              "seq_ids": [int(s.seq_id) for s in scenes], "files": {}, "errors": errors}
    if scenes:
        for fmt in options.formats:
            path = shard_path(out, task.split, task.index, fmt)
            make_dirs(path.parent)
            if fmt == "parquet":
                from admbench.shards.parquet import write_parquet_shard

                write_parquet_shard(scenes, path, row_group_size=options.row_group_size)
            else:
                from admbench.shards.mcap import write_mcap_shard

                write_mcap_shard(scenes, path, visualise=options.mcap_viz)
            record["files"][fmt] = file_entry(out, path)
    atomic_write_json(sidecar_path(out, task.split, task.index), record)
    return record



def _write_manifest(out: Path, options: ConvertOptions, inputs: dict[str, Any], planned: dict[str, int],
                    mine: list[ShardTask], done: dict[tuple[str, int], dict[str, Any]],
                    partition: tuple[int, int], workers: int, elapsed: float) -> dict[str, Any]:
    part = None if partition[1] == 1 else partition
    splits: dict[str, Any] = {}
    for split in options.splits:
        records = sorted((done[(t.split, t.index)] for t in mine if t.split == split), key=lambda r: r["index"])
        errors = [e for r in records for e in r["errors"]]
        name = errors_name(split, part)
        write_errors(out, name, errors)
        splits[split] = {
            "num_scenes": sum(r["num_scenes"] for r in records),
            "num_errors": len(errors),
            "errors": name,
            "num_shards_planned": planned[split],
            "shards": [{"index": r["index"], "num_scenes": r["num_scenes"], "seq_ids": r["seq_ids"],
                        "files": r["files"]} for r in records if r["num_scenes"]],
        }
        if part is not None:
            splits[split]["shard_indices"] = [r["index"] for r in records]
    manifest = {
        "schema_version": _schema_version(options.dataset),
        "dataset": options.dataset,
        **provenance(),
        "options": options.to_json(),
        "inputs": inputs,
        "run": {"workers": workers, "seconds": round(elapsed, 3)},
        "splits": splits,
    }
    if part is not None:
        manifest["partition"] = {"index": part[0], "count": part[1]}
    atomic_write_json(out / manifest_name(part), manifest)
    return manifest
