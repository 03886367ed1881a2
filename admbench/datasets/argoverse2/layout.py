"""The official Argoverse 2 on-disk layout, read in place: ``<root>/<split>/<scenario_id>/``, or a
plain folder of ``<scenario_id>/`` folders converted as one split (``--split NAME``; test when the
scenarios have no future rows).

Each scenario folder holds exactly ``scenario_<id>.parquet`` and ``log_map_archive_<id>.json``,
with ``<id>`` the folder's name (the av2-api and every AV2 data loader rely on that). A folder
that lacks either file, or names a different id, is refused with one line naming it; other files
in a folder are ignored (the official archives hold none, but a user's copy may hold notes).

As in an Argoverse 1 split folder, the two files must be the folder's own: a symbolic link is
refused before it is opened (a map archive linked to ``/etc/passwd`` would otherwise be read and
its text end up in ``errors.jsonl``), and so is a scenario folder that links out of its split
folder. The root and split folders themselves may be links (the user chose them).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from admbench.core.files import refuse_link, refuse_link_out_of
from admbench.errors import AdmbenchError

SPLITS = ("train", "val", "test", "sample")


@dataclass(frozen=True)
class ScenarioFiles:
    """One scenario folder: its id and its two files."""

    scenario_id: str
    split: str
    scenario: Path  # scenario_<id>.parquet
    map: Path  # log_map_archive_<id>.json


def _kind(path: Path) -> str | None:
    """What stands at ``path`` when it is not a regular file (None: a regular file, or nothing)."""
    import stat

    try:
        mode = path.lstat().st_mode if not path.exists() else path.stat().st_mode
    except OSError:
        return None
    if stat.S_ISREG(mode):
        return None
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISLNK, "a broken link"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


def _require_file(path: Path, folder: Path, pattern: str, missing: str) -> None:
    """Refuse, precisely, a scenario folder whose ``path`` is absent or not a regular file."""
    kind = _kind(path)
    if kind is not None:
        raise AdmbenchError(f"is {kind}, not a regular file", path)
    if not path.is_file():
        others = sorted(p.name for p in folder.glob(pattern) if p.name != path.name)
        hint = f" (found {', '.join(others)}: ids do not match the folder)" if others else ""
        raise AdmbenchError(missing + hint, folder)


def scenario_files(folder: str | Path, split: str) -> ScenarioFiles:
    """The two files of one scenario folder, checked (see the module docstring)."""
    folder = Path(folder)
    sid = folder.name
    parquet, archive = folder / f"scenario_{sid}.parquet", folder / f"log_map_archive_{sid}.json"
    if folder.is_symlink():
        refuse_link_out_of(folder, folder.parent)
    refuse_link(parquet)
    refuse_link(archive)
    _require_file(parquet, folder, "scenario_*.parquet", f"no scenario_{sid}.parquet in the scenario folder")
    _require_file(archive, folder, "log_map_archive_*.json", f"map file log_map_archive_{sid}.json missing")
    return ScenarioFiles(sid, split, parquet, archive)


def split_folders(root: str | Path, split: str, *, base: Path | None = None) -> list[ScenarioFiles]:
    """Every scenario of ``<root>/<split>/`` (or of the folder ``base``, a plain folder of scenario
    folders taken as ``split``), sorted by scenario id (a deterministic order)."""
    if split not in SPLITS:
        raise AdmbenchError(f"unknown split {split!r} (expected one of {', '.join(SPLITS)})")
    base = Path(root) / split if base is None else Path(base)
    if not base.is_dir():
        raise AdmbenchError(f"split folder not found (expected <root>/{split}/<scenario_id>/)", base)
    folders = sorted((p for p in base.iterdir() if p.is_dir()), key=lambda p: p.name)
    if not folders:
        raise AdmbenchError("no scenario folders", base)
    return [scenario_files(f, split) for f in folders]


def available_splits(root: str | Path) -> list[str]:
    """The splits of :data:`SPLITS` that ``root`` has a folder for."""
    root = Path(root)
    if not root.is_dir():
        raise AdmbenchError("AV2 root folder not found", root)
    return [s for s in SPLITS if (root / s).is_dir()]


@dataclass(frozen=True)
class Av2FolderRef:
    """What the converter streams for one AV2 scenario: its seq id and folder. ``data`` is empty
    because a worker reads the two small files in place (the parent only lists folders)."""

    seq_id: int
    name: str  # the scenario folder
    data: bytes = b""


class Av2SplitSource:
    """One split of an AV2 root, ``<root>/<split>/<scenario_id>/``, in the converter's source API
    (``split``, ``location``, ``seq_ids()``, ``iter_files(wanted)``)."""

    # what iter_files yields is a folder reference, read by a worker: the converter may hold every
    # task before submitting any (to order them largest first) without reading a byte
    holds_files = True

    def __init__(self, root: str | Path, split: str, *, plain: bool = False) -> None:
        self.split = split
        # plain: ``root`` itself holds the scenario folders (``convert --root FOLDER --split NAME``)
        self.location = Path(root) if plain else Path(root) / split
        self._plain = plain
        self._by_id: dict[int, Path] | None = None

    def _index(self) -> dict[int, Path]:
        if self._by_id is None:
            from admbench.datasets.argoverse2.scenario import seq_id_of

            by_id: dict[int, Path] = {}
            for files in split_folders(self.location.parent, self.split,
                                       base=self.location if self._plain else None):
                sid = seq_id_of(files.scenario_id)
                if sid in by_id:
                    raise AdmbenchError(f"scenarios {by_id[sid].name} and {files.scenario_id} share seq id {sid} "
                                        "(their UUIDs agree in the first 60 bits)", self.location)
                by_id[sid] = files.scenario.parent
            self._by_id = dict(sorted(by_id.items()))
        return self._by_id

    def seq_ids(self) -> list[int]:
        return list(self._index())

    def iter_files(self, wanted: set[int] | None = None):
        for sid, folder in self._index().items():
            if wanted is None or sid in wanted:
                yield Av2FolderRef(sid, str(folder))

    def __len__(self) -> int:
        return len(self._index())


def discover_av2_sources(roots: list[Path], splits: tuple[str, ...] | None = None) -> dict[str, Av2SplitSource]:
    """{split: source} for the AV2 splits under ``roots``, in train/val/test/sample order; a split
    found under two roots is an error. A root is either an AV2 root holding split folders
    (``<root>/<split>/<scenario_id>/``) or a plain folder of scenario folders, which is the split
    ``splits`` names (one only) or, without one, the test split when its scenarios have no future
    rows (:func:`plain_folder_split`)."""
    found: dict[str, Av2SplitSource] = {}
    for root in roots:
        have = available_splits(root)
        if not have and is_scenario_folder_set(root):
            sources = [Av2SplitSource(root, plain_folder_split(root, splits), plain=True)]
        elif not have:
            raise AdmbenchError("no argoverse2 split found: expected <root>/<split>/<scenario_id>/ (split one of "
                                f"{', '.join(SPLITS)}), or a folder of <scenario_id>/ folders with --split NAME", root)
        else:
            sources = [Av2SplitSource(root, split) for split in have if splits is None or split in splits]
        for source in sources:
            if source.split in found:
                raise AdmbenchError(f"split {source.split} found twice ({found[source.split].location} and "
                                    f"{source.location})")
            found[source.split] = source
    return {s: found[s] for s in SPLITS if s in found}


def _scenario_subfolders(folder: Path, limit: int = 8) -> list[Path]:
    """Up to ``limit`` subfolders of ``folder`` that hold their own ``scenario_<name>.parquet``."""
    hits: list[Path] = []
    if not folder.is_dir():
        return hits
    with os.scandir(folder) as entries:  # d_type, no stat per entry: an AV1 data folder holds 200k CSVs
        for entry in entries:
            if entry.is_dir() and os.path.isfile(os.path.join(entry.path, f"scenario_{entry.name}.parquet")):
                hits.append(Path(entry.path))
                if len(hits) >= limit:
                    break
    return sorted(hits)


def is_scenario_folder_set(folder: str | Path) -> bool:
    """Whether ``folder`` directly holds AV2 scenario folders (``<scenario_id>/scenario_<id>.parquet``)."""
    return bool(_scenario_subfolders(Path(folder), 1))


def looks_like_av2(path: str | Path) -> bool:
    """Whether ``path`` looks like Argoverse 2 data: an AV2 root, a folder of scenario folders, one
    scenario folder or one scenario file (so that converting it as Argoverse 1 can say so)."""
    path = Path(path)
    if path.is_file():
        return path.name.startswith("scenario_") and path.suffix == ".parquet"
    if not path.is_dir():
        return False
    if (path / f"scenario_{path.name}.parquet").is_file() or is_scenario_folder_set(path):
        return True
    return any(is_scenario_folder_set(path / s) for s in SPLITS)


def plain_folder_split(folder: str | Path, splits: tuple[str, ...] | None) -> str:
    """The split a plain folder of scenario folders is converted as: the one ``--split`` names, or
    test when the first scenarios have no row past the observed window (test files hold the 50
    observed steps only); otherwise the split must be named."""
    folder = Path(folder)
    if splits is not None:
        if len(splits) != 1:
            raise AdmbenchError(f"a folder of scenario folders is one split; --split names {len(splits)} "
                                f"({', '.join(splits)})", folder)
        return splits[0]
    if has_futures(folder):
        raise AdmbenchError("a folder of scenario folders with futures: name its split with --split "
                            "(train, val or sample)", folder)
    return "test"


def has_futures(folder: str | Path, look: int = 3) -> bool:
    """Whether any of the first ``look`` scenarios of a plain folder has a row past the observed window."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    from admbench.scene.spec import ARGOVERSE2

    for sub in _scenario_subfolders(Path(folder), look):
        path = sub / f"scenario_{sub.name}.parquet"
        try:
            steps = pq.read_table(path, columns=["timestep"]).column("timestep")
        except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's to fix
            raise AdmbenchError(f"not a readable AV2 scenario file ({exc})", path) from None
        if len(steps) and pc.max(steps).as_py() >= ARGOVERSE2.num_history:
            return True
    return False
