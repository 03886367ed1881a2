"""A shard folder's manifest read strictly: every split, shard and file entry checked (names
confined to the folder, sizes and digests well formed) into :class:`SplitInfo`, :class:`Shard` and
:class:`ShardFile`, and the build options into :class:`BuildOptions`. :class:`ShardSet` opens a
folder with these."""

from __future__ import annotations

import json
import re
import shlex
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from admbench.datasets.registry import DEFAULT, get_dataset
from admbench.errors import AdmbenchError
from admbench.scene.spec import SPECS
from admbench.shards.errors import (
    ManifestError,
    ShardCorrupt,
    ShardMissing,
    ShardSetError,
    UnfinishedConversion,
    UnsafeShardName,
)
from admbench.shards.manifest import FORMAT_SUFFIX, MANIFEST, RUN_FILE, STATE_DIR, load_manifest

DEFAULT_DATASET = "argoverse1"  # manifests written before the dataset field existed
_SHA256 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True)
class ShardFile:
    """One file of a shard as the manifest records it; ``path`` is checked to lie in the folder."""

    format: str
    name: str
    path: Path
    nbytes: int
    sha256: str


@dataclass(frozen=True)
class Shard:
    split: str
    index: int
    seq_ids: tuple[int, ...]
    files: Mapping[str, ShardFile]

    @property
    def num_scenes(self) -> int:
        return len(self.seq_ids)

    def file(self, fmt: str) -> ShardFile:
        try:
            return self.files[fmt]
        except KeyError:
            raise ShardSetError(f"shard {self.index} of split {self.split!r} has no {fmt} file "
                                f"(it has: {', '.join(self.files) or 'none'})") from None


@dataclass(frozen=True)
class SplitInfo:
    """One split of the manifest: its shards in order, its counts."""

    name: str
    num_scenes: int
    num_errors: int
    errors: str | None
    shards: tuple[Shard, ...]

    @property
    def seq_ids(self) -> list[int]:
        """Every sequence id of the split, in shard order (what a submission must cover)."""
        return [i for s in self.shards for i in s.seq_ids]

    def files(self, fmt: str = "parquet") -> list[ShardFile]:
        return [s.file(fmt) for s in self.shards]

    def paths(self, fmt: str = "parquet") -> list[Path]:
        return [f.path for f in self.files(fmt)]


@dataclass(frozen=True)
class BuildOptions:
    """What the shards were built with. ``raw`` holds every option the manifest records, as
    written, so a field added by a later converter is readable without a change here."""

    dataset: str
    schema_version: Any
    radius: float
    num_history: int
    num_future: int
    formats: tuple[str, ...]
    mcap_viz: bool
    shard_size: int | None
    raw: Mapping[str, Any]

    def get(self, key: str, default: Any = None) -> Any:
        return self.raw.get(key, default)


def looks_like_shard_dir(path: Path) -> bool:
    """A folder a conversion wrote into (finished or not): what ``inspect`` treats as shards."""
    path = Path(path)
    return path.is_dir() and ((path / MANIFEST).is_file() or (path / STATE_DIR / RUN_FILE).is_file()
                              or any(path.glob("manifest.part-*-of-*.json")))


def _resume_hint(root: Path) -> str:
    """The command that finishes the conversion that owns ``root`` (from its run record)."""
    parts = sorted(root.glob("manifest.part-*-of-*.json"))
    if parts:
        return (f"it holds {len(parts)} partial manifest(s) ({parts[0].name}, ...): convert every partition, then "
                f"combine them with `admbench convert merge {root} --out {root}`")
    try:
        run = json.loads((root / STATE_DIR / RUN_FILE).read_text())
        inputs, flags = run.get("inputs", {}), run.get("flags")
        words = ["admbench", "convert", "--root", *map(str, inputs["roots"])]
        if inputs.get("maps") is not None:
            words += ["--maps", str(inputs["maps"])]
        words += ["--out", str(root)]
        if flags is None:  # a run file written before the flags were recorded
            dataset = get_dataset(run.get("options", {}).get("dataset") or DEFAULT)
            words += ["--dataset", dataset.alias] if dataset.name != DEFAULT else []  # the default takes no flag
            tail = " (with the options it was started with)"
        else:
            words += [str(w) for w in flags]
            tail = ""
        cmd = " ".join(shlex.quote(w) for w in words)
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError, AdmbenchError):
        cmd, tail = f"admbench convert --root ... --maps ... --out {root}", " (with the options it was started with)"
    return f"resume it by running the same command again: `{cmd}`{tail}"


def _read_manifest(root: Path) -> dict[str, Any]:
    if not root.exists():
        raise ShardSetError("shard directory not found", root)
    if not root.is_dir():
        raise ShardSetError("is not a shard directory (expected a folder holding manifest.json)", root)
    file = root / MANIFEST
    if not file.is_file():
        if looks_like_shard_dir(root):  # a run record or partial manifests: a conversion started here
            raise UnfinishedConversion(f"no {MANIFEST}: the conversion into this folder did not finish; "
                                       + _resume_hint(root), root)
        raise ShardSetError(f"not an admbench shard directory (no {MANIFEST}; write one with admbench convert)",
                            root)
    doc = load_manifest(file)
    if "partition" in doc:
        raise UnfinishedConversion("is one partition's manifest, not a complete one; combine the partitions "
                                   f"with `admbench convert merge ... --out {root}`", file)
    return doc


def _int(value: Any, what: str, file: Path) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ManifestError(f"{what} must be a non-negative integer (got {value!r})", file)
    return value


def confined_name(root: Path, name: Any, suffix: str, file: Path, *, kind: str = "shard",
                  real_root: Path | None = None) -> Path:
    """``root/name`` if ``name`` is a plain relative name ending in ``suffix`` whose real path (links
    resolved) lies inside ``root``: what a manifest may name (``file``: the manifest, for messages;
    ``kind``: what the name is of, a format or "errors"). The readers and ``convert merge`` share it,
    so no manifest sends either out of its folder."""
    if not isinstance(name, str) or not name:
        raise ManifestError(f"a {kind} file has no name (got {name!r})", file)
    pure = PurePosixPath(name)
    if pure.is_absolute() or "\\" in name or ".." in pure.parts:
        raise UnsafeShardName(f"shard name {name!r} points outside the shard folder", file)
    if pure.suffix != suffix:
        raise UnsafeShardName(f"shard name {name!r} does not end in {suffix} (its format: {kind})", file)
    path = root / pure
    real = path.resolve()
    if not real.is_relative_to(real_root or root.resolve()):
        raise UnsafeShardName(f"shard name {name!r} resolves outside the shard folder (to {real})", file)
    return path


def _file(root: Path, real_root: Path, fmt: Any, entry: Any, file: Path) -> ShardFile:
    if fmt not in FORMAT_SUFFIX:
        raise ManifestError(f"unknown shard format {fmt!r} (known: {', '.join(FORMAT_SUFFIX)})", file)
    if not isinstance(entry, dict):
        raise ManifestError(f"a {fmt} file entry is not an object", file)
    path = confined_name(root, entry.get("name"), FORMAT_SUFFIX[fmt], file, kind=fmt, real_root=real_root)
    nbytes = _int(entry.get("bytes"), f"{entry['name']}: bytes", file)
    digest = entry.get("sha256")
    if not isinstance(digest, str) or not _SHA256.fullmatch(digest):
        raise ManifestError(f"{entry['name']}: sha256 is not 64 hex digits (got {digest!r})", file)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ShardMissing(f"listed in {file} but missing", path) from None
    except OSError as exc:
        raise ShardMissing(f"listed in {file} but cannot be read ({exc.strerror})", path) from None
    if not path.is_file():
        raise ShardCorrupt("is not a regular file", path)
    if st.st_size != nbytes:
        raise ShardCorrupt(f"{st.st_size} bytes, the manifest says {nbytes} (truncated or modified)", path)
    return ShardFile(fmt, entry["name"], path, nbytes, digest)


def _split(root: Path, real_root: Path, name: str, doc: Any, file: Path) -> SplitInfo:
    if not isinstance(doc, dict) or not isinstance(doc.get("shards"), list):
        raise ManifestError(f"split {name!r} has no list of shards", file)
    shards = []
    for k, rec in enumerate(doc["shards"]):
        if not isinstance(rec, dict) or not isinstance(rec.get("files"), dict) or not rec["files"]:
            raise ManifestError(f"split {name!r}: shard #{k} lists no files", file)
        ids = rec.get("seq_ids")
        if not isinstance(ids, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids):
            raise ManifestError(f"split {name!r}: shard #{k} has no list of integer seq_ids", file)
        if "num_scenes" in rec and _int(rec["num_scenes"], f"split {name!r}: shard #{k} num_scenes", file) != len(ids):
            raise ManifestError(f"split {name!r}: shard #{k} lists {len(ids)} seq ids for {rec['num_scenes']} scenes",
                                file)
        files = {fmt: _file(root, real_root, fmt, entry, file) for fmt, entry in rec["files"].items()}
        index = _int(rec.get("index", k), f"split {name!r}: shard #{k} index", file)
        shards.append(Shard(name, index, tuple(ids), files))
    total = sum(s.num_scenes for s in shards)
    if _int(doc.get("num_scenes"), f"split {name!r}: num_scenes", file) != total:
        raise ManifestError(f"split {name!r}: num_scenes is {doc['num_scenes']}, its shards list {total}", file)
    all_ids = np.fromiter((i for s in shards for i in s.seq_ids), dtype=np.int64, count=total)
    if np.unique(all_ids).size != total:
        raise ManifestError(f"split {name!r} lists a seq id more than once", file)
    errors = doc.get("errors")
    return SplitInfo(name, total, _int(doc.get("num_errors", 0), f"split {name!r}: num_errors", file),
                     errors if isinstance(errors, str) else None, tuple(shards))


def _options(manifest: Mapping[str, Any], file: Path) -> BuildOptions:
    opts = manifest["options"]
    if not isinstance(opts, dict):
        raise ManifestError("options is not an object", file)
    radius = opts.get("radius")
    if isinstance(radius, bool) or not isinstance(radius, int | float) or not radius > 0:
        raise ManifestError(f"options.radius must be a positive number (got {radius!r})", file)
    formats = opts.get("formats", list(FORMAT_SUFFIX))
    if not isinstance(formats, list) or not all(f in FORMAT_SUFFIX for f in formats):
        raise ManifestError(f"options.formats must list formats among {', '.join(FORMAT_SUFFIX)} (got {formats!r})",
                            file)
    dataset = manifest.get("dataset", opts.get("dataset", DEFAULT_DATASET))
    if dataset not in SPECS:
        raise ManifestError(f"dataset {dataset!r} is none this admbench knows ({', '.join(SPECS)})", file)
    spec = SPECS[dataset]  # the time axis of the shards' dataset (admbench.scene.spec)
    shard_size = opts.get("shard_size")
    return BuildOptions(
        dataset=str(dataset),
        schema_version=manifest["schema_version"],
        radius=float(radius),
        # the lengths are the dataset's (20 + 30 for argoverse1, 50 + 60 for argoverse2); a manifest
        # that records its own lengths is taken at its word
        num_history=_int(opts.get("num_history", spec.num_history), "options.num_history", file),
        num_future=_int(opts.get("num_future", spec.num_future), "options.num_future", file),
        formats=tuple(formats),
        mcap_viz=bool(opts.get("mcap_viz", False)),
        shard_size=shard_size if isinstance(shard_size, int) else None,
        raw=dict(opts),
    )
