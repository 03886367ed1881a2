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
import os
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, TypeVar

import pyarrow as pa

from admbench.core.arrow_buffer import read_arrow_buffer
from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.splits import canonical_split
from admbench.shards.errors import (
    ManifestError,
    ModelMismatch,
    SchemaMismatch,
    ShardCorrupt,
    ShardMissing,
    UnknownSplit,
)
from admbench.shards.folder import (
    BuildOptions,
    Shard,
    ShardFile,
    SplitInfo,
    _options,
    _read_manifest,
    _split,
    confined_name,
    looks_like_shard_dir,
)
from admbench.shards.manifest import MANIFEST

T = TypeVar("T")
# (path, device, inode, size, mtime_ns) -> sha256 of the bytes read and checked in this process
_VERIFIED: dict[tuple[str, int, int, int, int], str] = {}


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

    def __fspath__(self) -> str:
        """The folder: an open ShardSet goes wherever its path would (``Path(shard_set)``, a message's
        file name), so a caller that opened it once passes it down instead of the path."""
        return str(self.root)

    def __str__(self) -> str:
        return str(self.root)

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


__all__ = ["BuildOptions", "Shard", "ShardFile", "ShardSet", "SplitInfo", "confined_name", "forget_verified",
           "looks_like_shard_dir"]
