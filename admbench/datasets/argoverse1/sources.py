"""Where scenario CSVs come from: split folders, or official ``.tar.gz`` archives read in place.

An Argoverse 1 split is either a folder ``<root>/<split>/data/<id>.csv`` or a gzipped tar whose
members are ``<split>/data/<id>.csv`` (the official ``forecasting_{split}_v1.1.tar.gz`` files, or
the mini archives of the test pack). Archives are streamed (``tarfile`` mode ``"r|gz"``) and never
extracted: nothing is written to disk, and a member's bytes go straight to the CSV reader.

Because an archive comes from outside, every member is checked before its bytes are used:
absolute paths, ``..`` components, links, devices, FIFOs, sparse files and any name that is not
``<split>/data/<int>.csv`` (or one of its parent directories) are refused with a message naming
the archive and the member, and so is any stray regular file (a README, a ``.DS_Store``): an
archive this reader accepts holds scenarios and nothing else. A truncated or corrupt archive is
reported with the last member read before it broke.

Split folder names (train, val, test_obs, forecasting_sample) map to the shard split names used
by the manifest and the reader (train, val, test, sample): see :data:`SHARD_SPLIT_NAMES`.
"""

from __future__ import annotations

import gzip
import re
import tarfile
import zlib
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from admbench.core.files import refuse_link
from admbench.datasets.argoverse1.csv_reader import MAX_CSV_BYTES, read_csv_file
from admbench.datasets.argoverse1.tar_members import member_kind, member_parts, why
from admbench.errors import AdmbenchError
from admbench.scene.splits import ARGOVERSE1_FOLDERS, split_name

# split folder name (as on disk and in archives) -> shard split name (manifest, read_scenario)
SHARD_SPLIT_NAMES: dict[str, str] = ARGOVERSE1_FOLDERS
FOLDER_NAMES: dict[str, str] = {v: k for k, v in SHARD_SPLIT_NAMES.items()}

_CSV_NAME = re.compile(r"([0-9]+)\.csv")
MAX_MEMBER_BYTES = MAX_CSV_BYTES  # the same cap as a plain file's, checked from the member header
_ARCHIVE_ERRORS = (tarfile.TarError, EOFError, zlib.error, OSError)


def split_for_reader(split: str) -> str:
    """The shard split name (train, val, test, sample) for a folder or shard split name."""
    return split_name(split)


def folder_for_split(split: str) -> str:
    """The split folder name (train, val, test_obs, forecasting_sample) for either naming."""
    return FOLDER_NAMES[split_for_reader(split)]


@dataclass(frozen=True)
class ScenarioFile:
    """One scenario CSV's bytes, its id and the name messages use (``archive!member`` or a path)."""

    seq_id: int
    name: str
    data: bytes


class SplitSource(ABC):
    """One split's scenario files, from a folder or an archive."""

    split: str  # folder name: train, val, test_obs, forecasting_sample
    location: Path  # the data folder, or the archive file

    @property
    def shard_split(self) -> str:
        """The shard split name (train, val, test, sample); pass it as ``read_scenario(split=...)``."""
        return SHARD_SPLIT_NAMES[self.split]

    @abstractmethod
    def seq_ids(self) -> list[int]:
        """Every scenario id of the split, ascending (an archive is read through once, then cached)."""

    @abstractmethod
    def iter_files(self, wanted: set[int] | None = None) -> Iterator[ScenarioFile]:
        """The split's files (only ``wanted`` ids if given): a folder in ascending id order, an archive
        in member order. Stops early once every wanted id has been yielded."""

    def __len__(self) -> int:
        return len(self.seq_ids())

    def __repr__(self) -> str:
        return f"{type(self).__name__}(split={self.split!r}, location={str(self.location)!r})"


class FolderSource(SplitSource):
    """``<root>/<split>/data/<id>.csv``. Files that do not end in ``.csv`` are ignored.

    As in an archive, a scenario must be a regular file: a symbolic link is refused before it is
    opened (a link named ``1.csv`` to ``/etc/passwd`` would otherwise be read, and its first line
    would end up in the error and in ``errors.jsonl``). The folder itself may be a link."""

    def __init__(self, data_dir: Path, split: str) -> None:
        self.location = Path(data_dir)
        self.split = folder_for_split(split)
        self._paths: dict[int, Path] | None = None

    def _index(self) -> dict[int, Path]:
        if self._paths is None:
            try:
                entries = sorted(p for p in self.location.iterdir() if p.suffix == ".csv")
            except OSError as exc:
                raise AdmbenchError(f"cannot list folder: {exc.strerror or exc}", self.location) from None
            paths: dict[int, Path] = {}
            for path in entries:
                match = _CSV_NAME.fullmatch(path.name)
                if not match:
                    raise AdmbenchError("scenario file name is not <integer id>.csv", path)
                seq_id = int(match.group(1))
                if seq_id in paths:
                    raise AdmbenchError(f"duplicate scenario id {seq_id} (also {paths[seq_id].name})", path)
                refuse_link(path)  # split folders, like archives, hold the scenario files themselves
                if not path.is_file():
                    raise AdmbenchError("not a regular file", path)
                paths[seq_id] = path
            self._paths = dict(sorted(paths.items()))
        return self._paths

    def seq_ids(self) -> list[int]:
        return list(self._index())

    def iter_files(self, wanted: set[int] | None = None) -> Iterator[ScenarioFile]:
        left = None if wanted is None else set(wanted)
        for seq_id, path in self._index().items():
            if left is not None:
                if not left:
                    return
                if seq_id not in left:
                    continue
                left.discard(seq_id)
            # never through a link, even one that replaced the file since the listing (O_NOFOLLOW)
            yield ScenarioFile(seq_id, str(path), read_csv_file(path, follow_links=False))


class ArchiveSource(SplitSource):
    """A ``.tar.gz`` whose members are ``<split>/data/<id>.csv``, streamed and never extracted."""

    def __init__(self, archive: Path, split: str | None = None) -> None:
        self.location = Path(archive)
        self.split = folder_for_split(split) if split is not None else self._first_split()
        self._ids: list[int] | None = None

    def _open(self) -> tuple[gzip.GzipFile, tarfile.TarFile]:
        """A forward-only tar stream (tarfile mode "r|") over a GzipFile, which, unlike tarfile's own
        "r|gz" decoder, checks the gzip CRC and length at the end of the stream."""
        try:
            gz = gzip.open(self.location, "rb")
        except OSError as exc:
            raise AdmbenchError(f"cannot open archive: {exc.strerror or exc}", self.location) from None
        try:
            return gz, tarfile.open(fileobj=gz, mode="r|")
        except _ARCHIVE_ERRORS as exc:
            gz.close()
            if isinstance(exc, (EOFError, zlib.error)):
                raise self._broken(None, exc) from None
            raise AdmbenchError(f"cannot read as a .tar.gz archive: {why(exc)}", self.location) from None

    def _members(self, tar: tarfile.TarFile) -> Iterator[tarfile.TarInfo]:
        """The archive's members, translating a broken stream into one AdmbenchError."""
        last = None
        while True:
            try:
                member = tar.next()
            except _ARCHIVE_ERRORS as exc:
                raise self._broken(last, exc) from None
            if member is None:
                return
            last = member.name
            yield member

    def _broken(self, last: str | None, exc: BaseException) -> AdmbenchError:
        where = f"after member {last!r}" if last else "before its first member"
        return AdmbenchError(f"archive is truncated or corrupt {where}: {why(exc)}", self.location)

    def _first_split(self) -> str:
        """The split folder named by the first member (every member is checked when read)."""
        gz, tar = self._open()
        try:
            for member in self._members(tar):
                parts = member_parts(self.location, member)
                if not parts:
                    continue
                if parts[0] not in SHARD_SPLIT_NAMES:
                    raise AdmbenchError(
                        f"member {member.name!r} is not under a split folder "
                        f"({', '.join(SHARD_SPLIT_NAMES)})",
                        self.location,
                    )
                return parts[0]
        finally:
            tar.close()
            gz.close()
        raise AdmbenchError("archive holds no members", self.location)

    def _scenario_id(self, member: tarfile.TarInfo) -> int | None:
        """The member's scenario id; None for a directory entry on the way to ``<split>/data/``."""
        parts = member_parts(self.location, member)
        if not parts:
            return None
        if parts[0] != self.split:
            raise AdmbenchError(
                f"member {member.name!r} is not under {self.split}/ (an archive holds one split)",
                self.location,
            )
        if member.isdir():
            if len(parts) == 1 or (len(parts) == 2 and parts[1] == "data"):
                return None
            raise AdmbenchError(f"unexpected directory member {member.name!r}", self.location)
        if not member.isreg() or member.issparse():
            raise AdmbenchError(
                f"member {member.name!r} is a {member_kind(member)}, not a regular file", self.location
            )
        match = _CSV_NAME.fullmatch(parts[-1]) if len(parts) == 3 and parts[1] == "data" else None
        if not match:
            raise AdmbenchError(
                f"member {member.name!r} is not {self.split}/data/<integer id>.csv", self.location
            )
        if member.size > MAX_MEMBER_BYTES:
            raise AdmbenchError(
                f"member {member.name!r} holds {member.size} bytes, more than a scenario CSV can "
                f"({MAX_MEMBER_BYTES})",
                self.location,
            )
        return int(match.group(1))

    def _checked_id(self, member: tarfile.TarInfo, seen: dict[int, str]) -> int | None:
        """The member's scenario id after every check (None: a directory entry), recorded in ``seen``."""
        seq_id = self._scenario_id(member)
        if seq_id is None:
            return None
        if seq_id in seen:
            raise AdmbenchError(
                f"members {seen[seq_id]!r} and {member.name!r} both hold scenario {seq_id}",
                self.location,
            )
        seen[seq_id] = member.name
        return seq_id

    def _stream(self, wanted: set[int] | None, read: bool) -> Iterator[tuple[int, str, bytes]]:
        left = None if wanted is None else set(wanted)
        seen: dict[int, str] = {}
        gz, tar = self._open()
        try:
            for member in self._members(tar):
                seq_id = self._checked_id(member, seen)
                if seq_id is None or (left is not None and seq_id not in left):
                    continue
                data = b""
                if read:
                    try:
                        handle = tar.extractfile(member)
                        data = handle.read() if handle is not None else b""
                    except _ARCHIVE_ERRORS as exc:
                        raise self._broken(member.name, exc) from None
                    if len(data) != member.size:
                        raise self._broken(member.name, EOFError("member data ends early"))
                yield seq_id, f"{self.location}!{member.name}", data
                if left is not None:
                    left.discard(seq_id)
                    if not left:
                        return
            try:  # drain to the end of the gzip stream so that its CRC and length are checked
                while gz.read(1 << 20):
                    pass
            except _ARCHIVE_ERRORS as exc:
                raise self._broken(next(reversed(seen.values()), None), exc) from None
            if wanted is None:
                self._ids = sorted(seen)
        finally:
            tar.close()
            gz.close()

    def seq_ids(self) -> list[int]:
        """Every scenario id, ascending. Listing is a full decompression pass (the ids are cached
        after it); the conversion streams the archive again rather than holding it decompressed: a
        full split decompresses to gigabytes (about 90 KB a scenario, as the mini archives hold:
        some 3.5 GB for the 39,472 val scenarios)."""
        if self._ids is None:
            for _ in self._stream(None, read=False):
                pass
        assert self._ids is not None
        return list(self._ids)

    def iter_files(self, wanted: set[int] | None = None) -> Iterator[ScenarioFile]:
        for seq_id, name, data in self._stream(wanted, read=True):
            yield ScenarioFile(seq_id, name, data)


def _is_archive(path: Path) -> bool:
    return path.name.endswith((".tar.gz", ".tgz"))


def discover_sources(inputs: Sequence[Path], splits: Sequence[str] | None = None) -> dict[str, SplitSource]:
    """Find the splits in ``inputs``; return {shard split name: source}, in train/val/test/sample order.

    Each input is an Argoverse root folder (holding split folders ``<split>/data`` and/or
    ``.tar.gz`` archives), a split folder itself (``<root>/<split>`` or ``<root>/<split>/data``),
    or an archive file. ``splits`` (either naming) keeps only those and requires each to exist.
    A split found twice (say an archive beside its extracted folder) is an error: pass the one
    you mean.
    """
    found: dict[str, SplitSource] = {}

    def add(source: SplitSource) -> None:
        key = source.shard_split
        if key in found:
            raise AdmbenchError(
                f"split {source.split} found twice: {found[key].location} and {source.location}; "
                "pass only the one to use"
            )
        found[key] = source

    for raw in inputs:
        path = Path(raw)
        if not path.exists():
            raise AdmbenchError("no such file or directory", path)
        if path.is_file():
            if not _is_archive(path):
                raise AdmbenchError("not a .tar.gz archive or a folder", path)
            add(ArchiveSource(path))
        elif path.name == "data" and path.parent.name in SHARD_SPLIT_NAMES:
            add(FolderSource(path, path.parent.name))
        elif path.name in SHARD_SPLIT_NAMES and (path / "data").is_dir():
            add(FolderSource(path / "data", path.name))
        else:
            before = len(found)
            for folder in SHARD_SPLIT_NAMES:
                if (path / folder / "data").is_dir():
                    add(FolderSource(path / folder / "data", folder))
            for archive in sorted(p for p in path.iterdir() if p.is_file() and _is_archive(p)):
                add(ArchiveSource(archive))
            if len(found) == before:
                raise AdmbenchError(
                    "no Argoverse split folders (<split>/data) or .tar.gz archives found here", path
                )
    if splits is not None:
        keep = [split_for_reader(s) for s in splits]
        missing = [s for s in keep if s not in found]
        if missing:
            raise AdmbenchError(
                f"split(s) {', '.join(missing)} not found in the inputs "
                f"(found: {', '.join(found) or 'none'})"
            )
        found = {k: found[k] for k in keep}
    order = list(FOLDER_NAMES)
    return dict(sorted(found.items(), key=lambda kv: order.index(kv[0])))
