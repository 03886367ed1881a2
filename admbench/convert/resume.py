"""Resuming a conversion: claiming the output folder for one run, the shards already finished, the
temporary files of a killed run, and the listings saved so that an archive is not listed twice."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from admbench.convert.options import SPLIT_ORDER, ConvertOptions, ShardTask
from admbench.convert.write import _versions
from admbench.core.atomic import make_dirs
from admbench.errors import AdmbenchError
from admbench.shards.manifest import (
    MANIFEST,
    RUN_FILE,
    STATE_DIR,
    atomic_write_json,
    read_json,
    shard_stem,
)


def _nothing_finished(out: Path) -> bool:
    """Whether a conversion run in ``out`` finished no shard and no manifest (so nothing ties ``out``
    to that run's inputs and options: a failed first run)."""
    state = out / STATE_DIR
    sidecars = [p for p in state.glob("*-[0-9][0-9][0-9][0-9][0-9].json")] if state.is_dir() else []
    return not sidecars and not any(out.glob("manifest*.json"))


def _clear_run(out: Path) -> None:
    """Remove a conversion run's own files from ``out`` (state, split folders, manifests)."""
    for child in out.iterdir():
        if child.name in (STATE_DIR, *SPLIT_ORDER) and child.is_dir():
            shutil.rmtree(child)
        elif child.name.startswith("manifest") and child.suffix == ".json":
            child.unlink()


def _prepare_out(out: Path, options: ConvertOptions, inputs: dict[str, Any], overwrite: bool,
                 flags: list[str] | None = None) -> None:
    """Claim ``out`` for this run: refuse a directory holding another run or unrelated files. A run
    that finished nothing (a failed first conversion) holds no claim: it is cleared and replaced."""
    run_file = out / STATE_DIR / RUN_FILE
    if out.exists() and not out.is_dir():
        raise AdmbenchError("exists and is not a directory", out)
    if overwrite and out.is_dir():
        if not run_file.is_file() and not (out / MANIFEST).is_file() and any(out.iterdir()):
            raise AdmbenchError("--overwrite refuses to clear a non-empty directory that holds no admbench shards",
                                out)
        _clear_run(out)
    want = {"options": {**_compatible(options.to_json()), **_versions(options.dataset)}, "inputs": inputs}
    if run_file.is_file():
        have = read_json(run_file)
        differs = have.get("options") != want["options"] or have.get("inputs") != want["inputs"]
        if differs and _nothing_finished(out):
            _clear_run(out)
        elif differs:
            diff = sorted(k for k in set(want["options"]) | set(have.get("options", {}))
                          if want["options"].get(k) != have.get("options", {}).get(k))
            if have.get("inputs") != want["inputs"]:
                diff.append("inputs (--root/--maps)")
            raise AdmbenchError(f"holds a conversion run with different options ({', '.join(diff)}); "
                                "use --overwrite to start over, or another --out", out)
    elif out.is_dir() and any(p.name != STATE_DIR for p in out.iterdir()):
        raise AdmbenchError("is not empty and holds no admbench conversion run; choose another --out", out)
    make_dirs(out)
    if not run_file.is_file():
        atomic_write_json(run_file, {**want, "flags": flags or []})


def _compatible(options: dict[str, Any]) -> dict[str, Any]:
    """The options a resumed run must share (a shard finished under on_error=fail is valid under skip)."""
    return {k: v for k, v in options.items() if k != "on_error"}


def _clean_tmp(out: Path, tasks: Sequence[ShardTask]) -> None:
    """Remove temporary files left by a killed run for the shards this run is about to (re)do."""
    for task in tasks:
        stem = shard_stem(task.split, task.index)
        for d, pattern in ((out / task.split, f".{stem}.*.tmp-*"), (out / STATE_DIR, f".{stem}.json.tmp-*")):
            if d.is_dir():
                for p in d.glob(pattern):
                    p.unlink(missing_ok=True)


def _listing_path(out: Path, split: str) -> Path:
    return out / STATE_DIR / f"listing-{split}.json"


def _listing(out: Path, split: str, source: Any) -> tuple[list[int], dict[str, Any]]:
    """The split's seq ids. Listing an archive is a full decompression pass, so a resumed run reuses
    the listing saved by the first one while the archive has the same path, size and mtime."""
    location = Path(source.location)
    if not location.is_file():  # a folder: listing it is a directory scan
        return list(source.seq_ids()), {}
    st = location.stat()
    key = {"location": str(location.resolve()), "bytes": st.st_size, "mtime_ns": st.st_mtime_ns}
    path = _listing_path(out, split)
    if path.is_file():
        try:
            cached = read_json(path)
        except AdmbenchError:
            cached = None
        if isinstance(cached, dict) and cached.get("key") == key:
            return list(cached["seq_ids"]), {}
    ids = list(source.seq_ids())
    return ids, {"key": key, "seq_ids": sorted(ids)}
