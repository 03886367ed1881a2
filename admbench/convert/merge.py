"""Merging partitions: partial manifests of one run checked against each other and combined into one
``manifest.json``, their files verified and copied in."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from admbench.convert.resume import _compatible
from admbench.core.atomic import make_dirs
from admbench.core.provenance import provenance
from admbench.errors import AdmbenchError
from admbench.shards.manifest import (
    FORMAT_SUFFIX,
    MANIFEST,
    atomic_write_json,
    errors_name,
    load_manifest,
    read_errors,
    write_errors,
)


def merge(inputs: Sequence[Path], out: Path) -> dict[str, Any]:
    """Combine partial manifests (``manifest.part-I-of-P.json`` files, or directories holding them)
    into ``out/manifest.json``, copying shard files into ``out`` when they live elsewhere.

    Checks: same schema version and options, one partition count, every partition once, no shard
    twice, every planned shard present, and each file's size and sha256.
    """
    from admbench.core.lock import output_lock

    out = Path(out)
    with output_lock(out, "admbench convert merge"):
        return _merge(inputs, out)


def _merge(inputs: Sequence[Path], out: Path) -> dict[str, Any]:
    """:func:`merge` once its output lock is held."""
    parts: list[tuple[Path, dict[str, Any]]] = []
    for p in inputs:
        p = Path(p)
        files = sorted(p.glob("manifest.part-*-of-*.json")) if p.is_dir() else [p]
        if not files:
            raise AdmbenchError("holds no partial manifest (manifest.part-I-of-P.json)", p)
        for f in files:
            part = load_manifest(f)
            _confine_part(f, part)
            parts.append((f.parent, part))
    first = parts[0][1]
    for root, m in parts:
        if "partition" not in m:
            raise AdmbenchError("is a complete manifest, not a partition", root)
        if m["schema_version"] != first["schema_version"]:
            raise AdmbenchError(f"schema version {m['schema_version']} differs from {first['schema_version']}", root)
        if _compatible(m["options"]) != _compatible(first["options"]):
            raise AdmbenchError("was converted with different options from the other partitions", root)
        if m["partition"]["count"] != first["partition"]["count"]:
            raise AdmbenchError("belongs to a run with a different --num-partitions", root)
    count = first["partition"]["count"]
    seen = sorted(m["partition"]["index"] for _, m in parts)
    if seen != list(range(count)):
        raise AdmbenchError(f"partitions given: {seen}; need each of 0..{count - 1} exactly once")
    make_dirs(out)
    splits: dict[str, Any] = {}
    for split in first["options"]["splits"]:
        planned = first["splits"][split]["num_shards_planned"]
        owned: dict[int, Path] = {}
        shards, errors = [], []
        for root, m in parts:
            s = m["splits"][split]
            if s["num_shards_planned"] != planned:
                raise AdmbenchError(f"split {split}: planned {s['num_shards_planned']} shards, others {planned}", root)
            for idx in s["shard_indices"]:
                if idx in owned:
                    raise AdmbenchError(f"split {split}: shard {idx} appears in two partitions ({owned[idx]})", root)
                owned[idx] = root
            for shard in s["shards"]:
                for entry in shard["files"].values():
                    _bring(root, out, entry)
                shards.append(shard)
            errors += read_errors(root, s["errors"])
        absent = sorted(set(range(planned)) - set(owned))
        if absent:
            raise AdmbenchError(f"split {split}: shard(s) {absent[:10]} are in no partition given")
        write_errors(out, errors_name(split, None), errors)
        splits[split] = {"num_scenes": sum(s["num_scenes"] for s in shards), "num_errors": len(errors),
                         "errors": errors_name(split, None), "num_shards_planned": planned,
                         "shards": sorted(shards, key=lambda s: s["index"])}
    options = dict(first["options"])
    options["on_error"] = "skip" if any(m["options"]["on_error"] == "skip" for _, m in parts) else "fail"
    manifest = {"schema_version": first["schema_version"], "dataset": options.get("dataset", "argoverse1"),
                **provenance(), "options": options,
                "inputs": first.get("inputs"), "run": {"merged_from": [str(r) for r, _ in parts]},
                "splits": splits}
    atomic_write_json(out / MANIFEST, manifest)
    return manifest


def _confine_part(file: Path, part: dict[str, Any]) -> None:
    """Refuse a partial manifest that names a file outside its folder (``../../etc/passwd``, an absolute
    path, a link out), with the readers' own check, before a byte is copied or a manifest written."""
    from admbench.shards.errors import ManifestError
    from admbench.shards.shardset import confined_name

    root = file.parent
    splits = part.get("splits")
    if not isinstance(splits, dict):
        raise ManifestError("splits is not an object", file)
    for name, split in splits.items():
        if not isinstance(split, dict) or not isinstance(split.get("shards"), list):
            raise ManifestError(f"split {name!r} has no list of shards", file)
        if split.get("errors") is not None:
            confined_name(root, split["errors"], ".jsonl", file, kind="errors")
        for k, shard in enumerate(split["shards"]):
            files = shard.get("files") if isinstance(shard, dict) else None
            if not isinstance(files, dict) or not files:
                raise ManifestError(f"split {name!r}: shard #{k} lists no files", file)
            for fmt, entry in files.items():
                if fmt not in FORMAT_SUFFIX or not isinstance(entry, dict):
                    raise ManifestError(f"split {name!r}: shard #{k} has an unknown or malformed {fmt!r} file", file)
                confined_name(root, entry.get("name"), FORMAT_SUFFIX[fmt], file, kind=fmt)


def _bring(root: Path, out: Path, entry: dict[str, Any]) -> None:
    """Check a partition's file and copy it into ``out`` unless it is already there (same directory)."""
    from admbench.core.atomic import copy_atomic
    from admbench.shards.manifest import check_file

    problem = check_file(root, entry)
    if problem:
        raise AdmbenchError(problem)
    src, dst = root / entry["name"], out / entry["name"]
    if src.resolve() == dst.resolve():
        return
    copy_atomic(src, dst)
