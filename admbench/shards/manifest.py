"""The shard directory's bookkeeping: atomic files, checksums, per-shard sidecars, manifest.json.

Layout (docs/convert.md)::

    O/manifest.json                          the whole run (or manifest.part-I-of-P.json per partition)
    O/<split>/<split>-<NNNNN>.parquet|.mcap  the shards
    O/<split>/errors.jsonl                   rejected scenes: {"file", "seq_id", "reason"} per line
    O/.convert/<split>-<NNNNN>.json          sidecar written after a shard's files are renamed in place

The sidecar is what makes a killed run resumable: a shard counts as done only when its sidecar
exists and every file it lists still has the recorded size and sha256, so a rerun redoes exactly
the shards that were not finished (and never writes a scene twice: shard contents are a pure
function of the sorted seq ids, and a redone shard replaces its files atomically).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from admbench.core.atomic import write_bytes_atomic
from admbench.errors import AdmbenchError

MANIFEST = "manifest.json"
STATE_DIR = ".convert"
RUN_FILE = "run.json"  # options + inputs of the run that owns this directory
FORMAT_SUFFIX = {"parquet": ".parquet", "mcap": ".mcap"}


def dumps(obj: Any, level: int = 0) -> str:
    """JSON with one key per line but lists of plain values (seq ids) on one line, so a manifest
    of 200k scenes stays a readable file of a few thousand lines."""
    pad, inner = " " * level, " " * (level + 1)
    if isinstance(obj, dict) and obj:
        items = [f"{inner}{json.dumps(str(k))}: {dumps(v, level + 1)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, list | tuple) and any(isinstance(v, dict | list | tuple) for v in obj):
        return "[\n" + ",\n".join(inner + dumps(v, level + 1) for v in obj) + "\n" + pad + "]"
    return json.dumps(obj)


def atomic_write_json(path: Path, obj: Any) -> None:
    """``obj`` as :func:`dumps` JSON at ``path``, atomically."""
    write_bytes_atomic(path, (dumps(obj) + "\n").encode())


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise AdmbenchError("file not found", path) from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AdmbenchError(f"not a readable JSON file ({exc})", path) from exc
    except RecursionError:
        raise AdmbenchError("nested too deeply to read (arrays or objects inside one another past the JSON reader's limit)", path) from None


def sha256_file(path: Path, block: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            h.update(chunk)
    return h.hexdigest()


def file_entry(root: Path, path: Path) -> dict[str, Any]:
    """The manifest's record of one file: name relative to the shard directory, bytes, sha256."""
    return {"name": path.relative_to(root).as_posix(), "bytes": path.stat().st_size, "sha256": sha256_file(path)}


def check_file(root: Path, entry: dict[str, Any]) -> str | None:
    """None when ``root/entry.name`` has the recorded size and sha256, else what is wrong."""
    path = root / entry["name"]
    if not path.is_file():
        return f"{path}: missing"
    size = path.stat().st_size
    if size != entry["bytes"]:
        return f"{path}: {size} bytes, manifest says {entry['bytes']}"
    if sha256_file(path) != entry["sha256"]:
        return f"{path}: sha256 differs from the manifest (corrupt or modified)"
    return None


def shard_stem(split: str, index: int) -> str:
    return f"{split}-{index:05d}"


def shard_path(root: Path, split: str, index: int, fmt: str) -> Path:
    return root / split / (shard_stem(split, index) + FORMAT_SUFFIX[fmt])


def sidecar_path(root: Path, split: str, index: int) -> Path:
    return root / STATE_DIR / f"{shard_stem(split, index)}.json"


def sidecar_is_valid(root: Path, record: dict[str, Any], formats: Iterable[str]) -> bool:
    """A finished shard: it lists every wanted format and each file checks out."""
    files = record.get("files", {})
    if record.get("num_scenes", 0) and set(files) != set(formats):
        return False
    return all(check_file(root, entry) is None for entry in files.values())


def part_suffix(partition: tuple[int, int] | None) -> str:
    return "" if partition is None or partition[1] == 1 else f".part-{partition[0]}-of-{partition[1]}"


def manifest_name(partition: tuple[int, int] | None) -> str:
    return f"manifest{part_suffix(partition)}.json"


def errors_name(split: str, partition: tuple[int, int] | None) -> str:
    return f"{split}/errors{part_suffix(partition)}.jsonl"


def write_errors(root: Path, name: str, errors: list[dict[str, Any]]) -> None:
    errors = sorted(errors, key=lambda e: (e["seq_id"], e["file"]))
    write_bytes_atomic(root / name, "".join(json.dumps(e) + "\n" for e in errors).encode())


def read_errors(root: Path, name: str) -> list[dict[str, Any]]:
    path = root / name
    if not path.is_file():
        return []
    try:
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise AdmbenchError(f"not a readable JSON-lines file ({exc})", path) from None
    except RecursionError:
        raise AdmbenchError("nested too deeply to read (arrays or objects inside one another past the JSON reader's limit)", path) from None


def load_manifest(path: Path) -> dict[str, Any]:
    """Read a manifest (a directory's manifest.json, or the given file) and check its top-level keys
    (:meth:`admbench.shards.shardset.ShardSet.open` checks the rest)."""
    from admbench.shards.errors import ManifestError

    file = path / MANIFEST if path.is_dir() else path
    try:
        manifest = json.loads(file.read_bytes())
    except FileNotFoundError as exc:
        raise ManifestError("file not found", file) from exc
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ManifestError(f"not a readable JSON file ({exc})", file) from exc
    except RecursionError:
        raise ManifestError("nested too deeply to read (arrays or objects inside one another past the JSON reader's limit)", file) from None
    if not isinstance(manifest, dict):
        raise ManifestError("not an admbench shard manifest (not a JSON object)", file)
    for key in ("schema_version", "options", "splits"):
        if key not in manifest:
            raise ManifestError(f"not an admbench shard manifest (no {key!r})", file)
    return manifest
