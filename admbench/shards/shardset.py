"""``ShardSet.open(dir)``: the one way any command reads a converted shard folder.

After mcap's ``make_reader``: one opener, one interface, one small exception hierarchy
(:mod:`admbench.shards.errors`). Training, eval, submission, render, the tables, the pipeline,
the benchmarks and ``inspect`` all go through it, so they all accept and refuse the same folders:

* **Complete manifests only.** A folder without ``manifest.json`` is an unfinished conversion
  (killed, or partitions never merged) and is refused with the command that finishes it; a
  manifest missing a key or holding a value of the wrong type is refused, naming the key.
* **Names confined to the folder.** A listed file must be a relative name with no ``..`` whose
  real path (symlinks resolved) lies inside the folder, with its format's suffix.
* **Cheap checks at open, full checks on read.** ``open`` stats every listed file (present, a
  regular file, the recorded size: a deleted or truncated shard is refused before any work);
  each file's sha256 is checked when it is first read in this process, over the very bytes that
  are then parsed (hashed in a thread while they are parsed; nothing parsed is handed out before
  its hash matched). Verification therefore costs one hash per shard per process and no second
  read; later reads of an unchanged file (same size, mtime and inode) read by path, only the
  columns they need. A file that changes afterwards is hashed again.
* **Everything up front when asked.** :meth:`ShardSet.verify_files` checks every file of the splits a
  command will read before its first step (``train``: train and val; ``eval``, ``submit``: the
  split), recording each in the same cache, so the reads that follow do not hash again.
* **Seq ids held to the shard.** A shard read whole must hold exactly the seq ids the manifest
  lists for it, in order, and a scene asked for by id must be in its shard: an edited manifest is
  refused where it is read.
* **What the shards were built with** (:class:`BuildOptions`): radius, history and horizon
  lengths, dataset, schema version, formats... :meth:`ShardSet.check_model` refuses a model
  configured for other shards.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import shlex
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, TypeVar

import numpy as np
import pyarrow as pa

from admbench.core.arrow_buffer import read_arrow_buffer
from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.spec import SPECS
from admbench.scene.splits import canonical_split
from admbench.shards.errors import (
    ManifestError,
    ModelMismatch,
    SchemaMismatch,
    ShardCorrupt,
    ShardMissing,
    ShardSetError,
    UnfinishedConversion,
    UnknownSplit,
    UnsafeShardName,
)
from admbench.shards.manifest import FORMAT_SUFFIX, MANIFEST, RUN_FILE, STATE_DIR, load_manifest

DEFAULT_DATASET = "argoverse1"  # manifests written before the dataset field existed
T = TypeVar("T")
_SHA256 = re.compile(r"[0-9a-f]{64}")
# (path, device, inode, size, mtime_ns) -> sha256 of the bytes read and checked in this process
_VERIFIED: dict[tuple[str, int, int, int, int], str] = {}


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


def _stat_key(path: Path, st: os.stat_result) -> tuple[str, int, int, int, int]:
    return (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _nothing() -> None:
    return None


def _sha256_in_thread(data: bytes | pa.Buffer) -> Callable[[], str]:
    """Start hashing ``data`` in a thread; the returned function waits for and returns the hex digest."""
    out: list[str] = []
    worker = threading.Thread(target=lambda: out.append(hashlib.sha256(data).hexdigest()), daemon=True)
    worker.start()

    def result() -> str:
        worker.join()
        return out[0]

    return result


def forget_verified() -> None:
    """Forget which files this process has checked, so that the next read of each hashes it again
    (what ``admbench bench loader`` does to time a first read beside an unverified one)."""
    _VERIFIED.clear()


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
            alias = get_dataset(run.get("options", {}).get("dataset") or "argoverse1").alias
            words += ["--dataset", alias] if alias != get_dataset("argoverse1").alias else []  # av1: the default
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


class ShardSet:
    """A converted shard folder whose manifest checked out (see the module docstring)."""

    def __init__(self, root: Path, manifest: dict[str, Any], options: BuildOptions,
                 splits: dict[str, SplitInfo]) -> None:
        self.root, self.manifest, self.options, self.splits = root, manifest, options, splits

    @classmethod
    def open(cls, root: str | Path) -> ShardSet:
        """Read and check ``root/manifest.json`` and stat every file it lists (see the module docstring)."""
        if isinstance(root, ShardSet):
            return root
        root = Path(root)
        doc = _read_manifest(root)
        file = root / MANIFEST
        options = _options(doc, file)
        if not isinstance(doc["splits"], dict):
            raise ManifestError("splits is not an object", file)
        real_root = root.resolve()
        splits = {name: _split(root, real_root, name, s, file) for name, s in doc["splits"].items()}
        return cls(root, doc, options, splits)

    def __repr__(self) -> str:
        counts = ", ".join(f"{k} {v.num_scenes}" for k, v in self.splits.items())
        return f"ShardSet({str(self.root)!r}: {counts})"

    # ---- the catalogue ---------------------------------------------------------------------------

    @property
    def split_names(self) -> tuple[str, ...]:
        return tuple(self.splits)

    @property
    def schema_version(self) -> Any:
        return self.options.schema_version

    def has_split(self, split: str) -> bool:
        return canonical_split(split) in self.splits

    def split(self, split: str) -> SplitInfo:
        name = canonical_split(split)
        if name not in self.splits:
            have = ", ".join(self.splits) or "none"
            raise UnknownSplit(f"no split {name!r} in the manifest (splits: {have})", self.root / MANIFEST)
        return self.splits[name]

    def seq_ids(self, split: str) -> list[int]:
        return self.split(split).seq_ids

    def num_scenes(self, split: str) -> int:
        return self.split(split).num_scenes

    def paths(self, split: str, fmt: str = "parquet") -> list[Path]:
        return self.split(split).paths(fmt)

    # ---- compatibility ---------------------------------------------------------------------------

    def require_readable(self) -> None:
        """Refuse shards of another scene schema version than this admbench reads (for their dataset)."""
        from admbench.shards.arrow_schema import SCHEMA_VERSIONS

        want = SCHEMA_VERSIONS[self.options.dataset]
        if self.schema_version != want:
            raise SchemaMismatch(f"shards written with scene schema version {self.schema_version}; this admbench "
                                 f"reads version {want} for {self.options.dataset}: convert the data again "
                                 "(admbench convert --overwrite)", self.root / MANIFEST)

    def check_model(self, model: Any, where: str | Path | None = None) -> None:
        """Refuse a model whose radius or history/horizon length differs from these shards'.

        ``model`` is a model (its ``config``), a config dataclass or a plain config dict; keys a
        config does not have (constant velocity has no radius) are not compared. A model
        configured for another radius would silently see lanes cut at the shards' radius."""
        cfg = getattr(model, "config", model)
        if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
            cfg = dataclasses.asdict(cfg)
        cfg = dict(cfg or {}) if isinstance(cfg, Mapping) or cfg is None else {}
        o = self.options
        wrong = [f"{key} {cfg[key]} (shards: {have})"
                 for key, have in (("radius", o.radius), ("num_history", o.num_history), ("num_future", o.num_future))
                 if cfg.get(key) is not None and float(cfg[key]) != float(have)]
        if wrong:
            name = getattr(model, "name", None)
            raise ModelMismatch(f"model{' ' + repr(name) if name else ''} was configured with {', '.join(wrong)}; "
                                f"it does not fit the shards in {self.root}: use shards converted with the "
                                "model's options or a model trained on these", where)

    # ---- verified reading ------------------------------------------------------------------------

    def _source(self, file: ShardFile) -> tuple[pa.Buffer | None, Callable[[], None]]:
        """What to parse ``file`` from, and the check to run once it is parsed.

        Already checked in this process and unchanged since (same size, mtime and inode): ``None``
        (read it by path, only the columns needed) and no check. Otherwise its bytes, read once and
        size-checked, and a check that waits for their sha256, computed in a thread while the caller
        parses the same bytes (hashlib and pyarrow both release the GIL), so on a machine with a
        core to spare the hash costs little more than reading every byte once."""
        try:
            if _VERIFIED.get(_stat_key(file.path, os.stat(file.path))) == file.sha256:
                return None, _nothing
            data, st = read_arrow_buffer(file.path)
            key = _stat_key(file.path, st)
        except FileNotFoundError:
            raise ShardMissing(f"listed in {self.root / MANIFEST} but missing", file.path) from None
        except OSError as exc:
            raise ShardCorrupt(f"cannot be read ({exc.strerror})", file.path) from None
        if data.size != file.nbytes:
            raise ShardCorrupt(f"{data.size} bytes, the manifest says {file.nbytes} (truncated or modified)",
                               file.path)
        digest = _sha256_in_thread(data)

        def check() -> None:
            if digest() != file.sha256:
                raise ShardCorrupt("sha256 differs from the manifest (corrupt or modified)", file.path)
            _VERIFIED[key] = file.sha256

        return data, check

    def _parse(self, file: ShardFile, parse: Callable[[Path, bytes | None], T]) -> T:
        """``parse(path, data)`` of a checked file: its result is returned only once the sha256 of
        the parsed bytes matched; a file that breaks the parser is reported by its checksum first."""
        self.require_readable()
        data, check = self._source(file)
        try:
            out = parse(file.path, data)
        except Exception:
            check()
            raise
        check()
        return out

    def read_table(self, shard: Shard, seq_ids: Iterable[int] | None = None, columns: list[str] | None = None):
        """A Parquet shard's rows (all, or those with the given seq ids) as a pyarrow Table, verified."""
        from admbench.shards.parquet import read_parquet_table

        return self._parse(shard.file("parquet"), lambda path, data: read_parquet_table(path, seq_ids, columns, data))

    def read_scenes(self, shard: Shard, fmt: str = "parquet", seq_ids: Iterable[int] | None = None) -> list[Scene]:
        """One shard's scenes (all, or those with the given seq ids), verified and validated, and held
        to the manifest: a whole shard must hold exactly the seq ids it lists, in order, and every id
        asked for must be there (a manifest whose ids were edited is refused, not half-believed)."""
        wanted = None if seq_ids is None else sorted(set(int(i) for i in seq_ids))
        if fmt == "parquet":
            from admbench.shards.parquet import read_parquet_shard

            scenes = self._parse(shard.file(fmt), lambda path, data: read_parquet_shard(path, wanted, data))
        else:
            from admbench.shards.mcap import read_mcap_scenes

            scenes = self._parse(shard.file(fmt), lambda path, data: read_mcap_scenes(
                path, None if data is None else memoryview(data)))
            if wanted is not None:
                keep = set(wanted)
                scenes = [s for s in scenes if s.seq_id in keep]
        got = [int(s.seq_id) for s in scenes]
        if wanted is None:
            self._check_ids(shard, fmt, got)
        else:
            listed, found = set(shard.seq_ids), set(got)
            absent = [i for i in wanted if i in listed and i not in found]
            if absent:
                raise ShardCorrupt(f"does not hold seq id {absent[0]}, which {MANIFEST} lists for it (manifest "
                                   "edited, or shard replaced)", shard.file(fmt).path)
        return scenes

    def _check_ids(self, shard: Shard, fmt: str, got: list[int]) -> None:
        """Refuse a shard whose scenes are not, in order, the seq ids its manifest entry lists."""
        if tuple(got) != shard.seq_ids:
            pairs = list(zip(got, shard.seq_ids))
            first = next((k for k, (a, b) in enumerate(pairs) if a != b), len(pairs))
            have = got[first] if first < len(got) else "nothing"
            want = shard.seq_ids[first] if first < len(shard.seq_ids) else "nothing"
            raise ShardCorrupt(f"scene #{first} is seq id {have}, {MANIFEST} lists {want} ({len(got)} scenes, "
                               f"{len(shard.seq_ids)} listed: manifest edited, or shard replaced)",
                               shard.file(fmt).path)

    def iter_scenes(self, split: str, fmt: str = "parquet") -> Iterator[Scene]:
        """Validated scenes of ``split``, one shard at a time (memory stays one shard's worth)."""
        for shard in self.split(split).shards:
            yield from self.read_scenes(shard, fmt)

    def load_scenes(self, split: str, seq_ids: Iterable[int] | None = None) -> list[Scene]:
        """The split's scenes (all, or those with the given seq ids), validated, in shard order.

        With ``seq_ids`` only the shards that list them are read (and, in them, only the row groups
        whose seq id statistics can hold them)."""
        info = self.split(split)
        if seq_ids is None:
            return [s for shard in info.shards for s in self.read_scenes(shard)]
        wanted = set(int(i) for i in seq_ids)
        missing = sorted(wanted - set(info.seq_ids))
        if missing:
            raise AdmbenchError(f"seq ids not in split {info.name!r}: {missing[:10]}", self.root)
        out: list[Scene] = []
        for shard in info.shards:
            mine = wanted.intersection(shard.seq_ids)
            if mine:
                out += self.read_scenes(shard, seq_ids=sorted(mine))
        return out

    def verify_files(self, splits: Iterable[str], fmt: str = "parquet", max_scenes: int | None = None) -> int:
        """Check the size and sha256 of every ``fmt`` file of ``splits`` (with ``max_scenes``: of the
        first shards that hold that many scenes of each) that this process has not verified yet, before
        a command's first step: a corrupt validation shard is refused before the first training step,
        not after an epoch. A file verified before and unchanged since (same size, mtime and inode)
        costs one ``stat``, and so do the later reads of every file checked here. Returns the number of
        files hashed."""
        self.require_readable()
        hashed = 0
        for split in splits:
            seen = 0
            for shard in self.split(split).shards:
                if max_scenes is not None and seen >= max_scenes:
                    break
                seen += shard.num_scenes
                data, check = self._source(shard.file(fmt))
                if data is not None:
                    del data
                    check()
                    hashed += 1
        return hashed

    def verify(self) -> tuple[int, list[str]]:
        """Re-read every file of every format, check its sha256, decode and validate every scene and
        compare its seq ids and split with the manifest; return (files checked, problems)."""
        problems: list[str] = []
        checked = 0
        for info in self.splits.values():
            for shard in info.shards:
                for fmt, f in shard.files.items():
                    checked += 1
                    try:
                        scenes = self.read_scenes(shard, fmt)
                        ids = tuple(int(s.seq_id) for s in scenes)
                        if ids != shard.seq_ids:
                            problems.append(f"{f.path}: holds seq ids {list(ids[:5])}..., the manifest lists "
                                            f"{list(shard.seq_ids[:5])}...")
                        elif any(s.split != info.name for s in scenes):
                            problems.append(f"{f.path}: holds scenes of another split than {info.name}")
                    except AdmbenchError as exc:
                        problems.append(str(exc))
                    except Exception as exc:  # a file that breaks a reader is corrupt, whatever the reader raises
                        problems.append(f"{f.path}: unreadable ({type(exc).__name__}: {exc})")
        return checked, problems


__all__ = ["BuildOptions", "Shard", "ShardFile", "ShardSet", "SplitInfo", "looks_like_shard_dir"]
