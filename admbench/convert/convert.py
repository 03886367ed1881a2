"""``admbench convert``: Argoverse 1 CSVs (folders or official archives) or Argoverse 2 scenario
folders -> scene shards + manifest.

How the work is cut and why:

* **Shards are fixed by the data, not by the run.** Per split the seq ids are sorted and cut into
  chunks of ``shard_size``; shard ``k`` of the run's global list (splits in order train, val,
  test, sample) belongs to partition ``k % P``. A rerun, a resumed run and ``P`` partitions merged
  therefore produce the same files, and no scene can land in two shards.
* **A shard is the unit of work.** The parent streams member bytes out of each source (an
  archive is read once per pass, in place) and hands a shard's files to a worker as soon as all
  of them have arrived; at most ``workers + 1`` shards are in flight and the bytes buffered for
  incomplete shards are capped (:data:`BUFFER_BYTES`), so memory does not grow with the dataset.
  A shard whose first file arrives when the buffer is full is left for another pass over the
  source (an archive sorted by id, as the official ones are, needs one pass). When there are
  fewer shards than twice the workers (a small dataset), a shard's files are cut into pieces that
  several workers convert; one worker then writes the shard from the pieces' scenes, in file
  order, so the files are those of one worker (the scenes cross process boundaries twice, ~1.8 ms
  of pickling per AV2 scene, which is why large runs keep whole shards).
* **Workers** load the HD map lazily, once per city each, and write each shard's files under a
  temporary name, rename them, then write a sidecar ``O/.convert/<split>-<NNNNN>.json`` with
  sizes and sha256. A shard is done exactly when its sidecar checks out, so a run killed at any
  moment (``kill -9`` included) and started again redoes only unfinished shards.
* ``on_error="fail"`` stops at the first bad scene, naming it, and never writes that shard;
  ``"skip"`` writes the shard without it and lists it in ``<split>/errors.jsonl``.
* **Argoverse 2** (``dataset="av2"``): the inputs are AV2 roots (``<split>/<scenario_id>/``) and
  the maps come with the scenarios, so there is no ``maps`` argument and no map to load per
  worker. The parent only lists the folders (seq id = the UUID's first 60 bits); a worker reads a
  scenario's Parquet and map archive in place. Everything else (shards, sidecars, resume,
  partitions, merge) is the same; the manifest and the recorded options carry the ``dataset``.
"""

from __future__ import annotations

import multiprocessing
import shutil
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from admbench.core.atomic import make_dirs
from admbench.core.options import option
from admbench.core.provenance import provenance
from admbench.core.workers import one_thread_per_worker
from admbench.errors import AdmbenchError, OptionError
from admbench.scene.contract import RADIUS
from admbench.scene.splits import SPLITS, canonical_split, split_name
from admbench.shards.manifest import (
    FORMAT_SUFFIX,
    MANIFEST,
    RUN_FILE,
    STATE_DIR,
    atomic_write_json,
    errors_name,
    file_entry,
    load_manifest,
    manifest_name,
    read_errors,
    read_json,
    shard_path,
    shard_stem,
    sidecar_is_valid,
    sidecar_path,
    write_errors,
)

SPLIT_ORDER = SPLITS
FORMATS = ("parquet", "mcap")
BUFFER_BYTES = 128 << 20  # raw CSV bytes held for shards still waiting for files
# Decompressed archive bytes the listings may hold so that the conversion does not decompress those
# archives a second time (the three mini archives: 274 MB; a full split is larger and holds nothing)
LISTING_KEEP_BYTES = 384 << 20
DEFAULT_SHARD_SIZE = 512  # ~0.35 GB per worker while a shard is built (1024: ~0.55 GB)
STAGE_CHUNK = 64  # files that go through each stage of the per-scene path together (convert_files)


ON_ERROR = ("fail", "skip")
# the options that decide the bytes of the output: recorded in the manifest as ``options``, in this order
RECORDED = ("splits", "shard_size", "formats", "mcap_viz", "on_error", "radius", "row_group_size", "limit",
            "dataset", "centerline")
DATASETS = ("av1", "av2", "argoverse1", "argoverse2")
CENTERLINES = ("json", "av2")  # admbench.maps.argoverse2_json.CENTERLINES


@dataclass(frozen=True)
class ConvertOptions:
    """How to convert: what :func:`convert` takes and what ``admbench convert``'s flags are built from.

    The fields in :data:`RECORDED` decide the output and are written to the manifest (a resumed
    or merged run must share them); the others only decide how the work is carried out."""

    splits: tuple[str, ...] | None = option(
        None, "Comma-separated splits (train,val,test_obs,forecasting_sample or test,sample); default: all found.",
        flag="--split")
    workers: int = option(1, "Worker processes.")
    shard_size: int = option(DEFAULT_SHARD_SIZE, "Scenes per shard (worker memory grows with it).")
    num_partitions: int = option(1, "Split the shards over this many independent runs (e.g. machines).")
    partition: int = option(0, "Which partition this run converts.")
    formats: tuple[str, ...] = option(FORMATS, "Comma-separated: parquet, mcap.", flag="--format")
    mcap_viz: bool = option(True, "Write the Foxglove channels (/scene/lanes, /scene/actors) into MCAP shards.")
    on_error: str = option("fail", "fail: stop at the first bad scene; skip: convert the rest and list rejects "
                           "in errors.jsonl.", choices=ON_ERROR)
    overwrite: bool = option(False, "Delete an existing run in --out and start over.")
    radius: float = option(RADIUS, "Lane radius (m) around actors (HiVT's local radius).", cli=False)
    row_group_size: int = option(1024, "Scenes per Parquet row group.", cli=False)
    limit: int | None = option(None, "First N scenes only (sorted ids, splits in order; benchmarks, quick looks).",
                               cli=False)
    progress: bool | None = option(None, "Progress (None: a bar on a terminal, a line every 10 s in a log; False: "
                                   "none).", cli=False)
    buffer_bytes: int = option(BUFFER_BYTES, "Raw CSV bytes held for shards still waiting for files.", cli=False)
    listing_keep_bytes: int = option(LISTING_KEEP_BYTES, "Decompressed archive bytes the listings may hold for "
                                     "the conversion (an archive that fits is decompressed once, not twice).",
                                     cli=False)
    dataset: str = option("argoverse1", "av1: Argoverse 1 CSVs + --maps; av2: Argoverse 2 roots "
                          "(<split>/<scenario_id>/ folders, maps inside).", choices=DATASETS)
    centerline: str = option("json", "Argoverse 2 lane centerlines: json, the map archive's own (a lane "
                             "without one gets av2's); av2, av2's get_lane_segment_centerline for every "
                             "lane (10 points from the boundaries).", choices=CENTERLINES)

    def check(self) -> None:
        """Reject values that cannot convert, naming the field."""
        if self.shard_size < 1:
            raise OptionError("shard_size", f"must be at least 1 (got {self.shard_size})")
        if self.workers < 1:
            raise OptionError("workers", f"must be at least 1 (got {self.workers})")
        if self.num_partitions < 1:
            raise OptionError("num_partitions", f"must be at least 1 (got {self.num_partitions})")
        if not 0 <= self.partition < self.num_partitions:
            raise OptionError("partition", f"must be in [0, {self.num_partitions}) for {self.num_partitions} "
                              f"partition(s) (got {self.partition})")
        if not any(f in self.formats for f in FORMATS):
            raise OptionError("formats", f"must name at least one of {', '.join(FORMATS)}")
        if self.on_error not in ON_ERROR:
            raise OptionError("on_error", f"must be fail or skip (got {self.on_error!r})")
        if self.limit is not None and self.limit < 1:
            raise OptionError("limit", f"must be at least 1 (got {self.limit})")
        if self.dataset not in DATASETS:
            raise OptionError("dataset", f"must be one of {', '.join(DATASETS)} (got {self.dataset!r})")
        if self.centerline not in CENTERLINES:
            raise OptionError("centerline", f"must be one of {', '.join(CENTERLINES)} (got {self.centerline!r})")
        if self.centerline != "json" and self.dataset not in ("av2", "argoverse2"):
            raise OptionError("centerline", "applies to Argoverse 2 maps only (--dataset av2)")

    def to_json(self) -> dict[str, Any]:
        """The recorded options, as the manifest stores them (``centerline`` only when not the default
        ``json``, so that runs converted without the option keep their manifests and resume)."""
        out = {name: list(v) if isinstance(v := getattr(self, name), tuple) else v for name in RECORDED}
        if out["centerline"] == "json":
            del out["centerline"]
        return out


@dataclass
class ShardTask:
    split: str
    index: int
    seq_ids: list[int]
    files: list[Any] = field(default_factory=list)  # ScenarioFile, filled while streaming
    nbytes: int = 0


def normalise_splits(names: Iterable[str] | None) -> tuple[str, ...] | None:
    """Map folder names (test_obs, forecasting_sample) to shard split names; None = every split found."""
    if names is None:
        return None
    out = []
    for name in names:
        name = name.strip()
        if not name:
            continue
        out.append(split_name(name))
    return tuple(s for s in SPLIT_ORDER if s in out)


def _schema_version(dataset: str = "argoverse1") -> Any:
    from admbench.shards.arrow_schema import SCHEMA_VERSIONS

    return SCHEMA_VERSIONS[dataset]


def _versions(dataset: str = "argoverse1") -> dict[str, Any]:
    """The on-disk format versions: shards written under other versions are not resumed."""
    from admbench.shards.mcap_schema import DATASET_MESSAGE_VERSION, SCENE_MESSAGE_VERSION

    mcap = SCENE_MESSAGE_VERSION if dataset == "argoverse1" else DATASET_MESSAGE_VERSION
    return {"parquet_schema_version": _schema_version(dataset), "mcap_scene_version": mcap}


# --- worker side -----------------------------------------------------------------------------------

_HDMAP: Any = None


def _init_worker(hdmap: Any, cities: dict[str, Any] | None = None) -> None:
    """A worker's start: the map (with the cities the parent already loaded), one torch thread."""
    global _HDMAP
    _HDMAP = hdmap
    if hdmap is not None and cities:
        hdmap.install(cities)
    one_thread_per_worker()


def _load_maps() -> None:
    """Load every city of the worker's map not loaded yet (the warm-up task; a no-op when the parent
    handed them over), so the first shard does not wait."""
    if _HDMAP is None:  # AV2: every scenario brings its own map
        return
    _HDMAP.load_all()


def scene_stages(*, split: str, hdmap: Any, radius: float, dataset: str,
                 centerline: str = "json") -> list[Callable[[Any, Any], Any]]:
    """The per-scene path cut into stages, each ``stage(file, previous stage's result)``; the last
    returns the validated Scene. Argoverse 1: parse the CSV bytes, frame. Argoverse 2: read the
    scenario Parquet, read its map archive, frame. A file meets its checks in the same order as in
    one pass, so each bad file fails with the same message."""
    from admbench.scene.frames import build_scene

    def framed(raw: Any, city_map: Any) -> Any:
        scene = build_scene(raw, city_map, split, radius=radius)
        scene.validate()
        return scene

    if dataset == "argoverse2":
        from admbench.datasets.argoverse2.layout import scenario_files
        from admbench.datasets.argoverse2.scenario import read_av2_scenario, to_raw_scene
        from admbench.maps.argoverse2_json import read_av2_map

        def scenario(f: Any, _: Any) -> tuple[Any, Any]:
            files = scenario_files(f.name, split)
            return files, to_raw_scene(read_av2_scenario(files.scenario, split=split))

        def log_map(f: Any, read: tuple[Any, Any]) -> tuple[Any, Any]:
            files, raw = read
            city_map = read_av2_map(files.map, scenario_id=files.scenario_id, centerline=centerline)
            if raw.seq_id != f.seq_id:
                raise AdmbenchError(f"scenario id gives seq id {raw.seq_id}, the listing said {f.seq_id}", f.name)
            return raw, city_map

        return [scenario, log_map, lambda _f, read: framed(*read)]
    from admbench.datasets.argoverse1.csv_reader import read_scenario

    return [lambda f, _: read_scenario(f.data, name=f.name, split=split, seq_id=f.seq_id),
            lambda _f, raw: framed(raw, hdmap)]


def convert_scene(data: bytes, *, name: str, split: str, seq_id: int, hdmap: Any, radius: float,
                  dataset: str = "argoverse1") -> Any:
    """One CSV's bytes (AV1), or one scenario folder named ``name`` (AV2) -> a validated Scene."""
    from admbench.datasets.argoverse1.sources import ScenarioFile

    result: Any = None
    f = ScenarioFile(seq_id=seq_id, name=name, data=data)
    for stage in scene_stages(split=split, hdmap=hdmap, radius=radius, dataset=dataset):
        result = stage(f, result)
    return result


def convert_shard(task: ShardTask, out: Path, options: ConvertOptions, hdmap: Any = None) -> dict[str, Any]:
    """Convert one shard's files and write its shard files + sidecar; return the sidecar record."""
    scenes, errors = convert_files(task, options, hdmap)
    return write_shard(task, scenes, errors, out, options)


def _reason(exc: Exception) -> str:
    return str(exc) if isinstance(exc, AdmbenchError) else f"{type(exc).__name__}: {exc}"


def convert_files(task: ShardTask, options: ConvertOptions, hdmap: Any = None) -> tuple[list[Any], list[dict]]:
    """The scenes of ``task.files`` (in their order) and the rejected ones' error records.

    The files go through the stages of :func:`scene_stages` :data:`STAGE_CHUNK` at a time, each
    stage over the whole chunk before the next: one library's code (pyarrow, msgspec, the framing's
    numpy and torch) then stays hot in the core's caches, which made an Argoverse 2 scene ~10 %
    cheaper than going file by file (docs/convert.md). The outcome is that of one file at a time:
    scenes and errors in file order, and with ``on_error="fail"`` the first bad file in file order
    is the one named (a chunk's later files are converted in vain before the error is raised)."""
    hdmap = hdmap if hdmap is not None else _HDMAP
    stages = scene_stages(split=task.split, hdmap=hdmap, radius=options.radius, dataset=options.dataset,
                          centerline=options.centerline)
    scenes, errors = [], []
    files, task.files = task.files, []
    for start in range(0, len(files), STAGE_CHUNK):
        chunk = files[start:start + STAGE_CHUNK]
        files[start:start + len(chunk)] = [None] * len(chunk)
        results: list[Any] = [None] * len(chunk)
        failed: dict[int, Exception] = {}
        for n, stage in enumerate(stages):
            for i, f in enumerate(chunk):
                if i in failed:
                    continue
                try:
                    results[i] = stage(f, results[i])
                except Exception as exc:  # any failure of one file is that file's error, named with it
                    failed[i] = exc
            if n == 0:  # the CSV bytes are parsed: release them
                chunk = [replace(f, data=b"") if f.data else f for f in chunk]
        for i, f in enumerate(chunk):
            if i not in failed:
                scenes.append(results[i])
            elif options.on_error == "fail":
                raise AdmbenchError(f"scene {f.seq_id} ({f.name}) rejected: {_reason(failed[i])} "
                                    "(use --on-error skip to convert the rest and list rejected scenes)") from None
            else:
                errors.append({"file": f.name, "seq_id": int(f.seq_id), "reason": _reason(failed[i])})
    return scenes, errors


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


# --- parent side -----------------------------------------------------------------------------------


def resume_flags(options: ConvertOptions) -> list[str]:
    """The flags, beyond --root/--maps/--out, of the ``admbench convert`` that ``options`` came from
    (every command-line option not at its default, --overwrite left out): recorded in the run file
    so that the hint of an unfinished conversion is exactly the command that resumes it."""
    words: list[str] = []
    for f in fields(ConvertOptions):
        value, default = getattr(options, f.name), f.default
        if not f.metadata.get("cli") or f.name == "overwrite" or value == default:
            continue
        flag = f.metadata.get("flag") or "--" + f.name.replace("_", "-")
        if f.name == "dataset":
            value = {"argoverse1": "av1", "argoverse2": "av2"}.get(value, value)
            if value == "av1":
                continue
        if isinstance(value, bool):
            words.append(flag if value else f"--no-{flag[2:]}")
        elif isinstance(value, tuple):
            words += [flag, ",".join(map(str, value))]
        else:
            words += [flag, str(value)]
    return words


def library_only(options: ConvertOptions) -> dict[str, Any]:
    """Recorded options that no flag sets, where they differ from the default (a library call's)."""
    return {f.name: getattr(options, f.name) for f in fields(ConvertOptions)
            if f.name in RECORDED and not f.metadata.get("cli") and getattr(options, f.name) != f.default}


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


def _listing(out: Path, split: str, source: Any, keep_bytes: int = 0) -> tuple[list[int], dict[str, Any]]:
    """The split's seq ids. Listing an archive is a full decompression pass, so a resumed run reuses
    the listing saved by the first one while the archive has the same path, size and mtime, and a
    fresh listing holds the decompressed archive when it fits in ``keep_bytes`` (``source.kept_bytes``)."""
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
    ids = list(source.seq_ids(keep_bytes=keep_bytes))
    return ids, {"key": key, "seq_ids": sorted(ids)}


def refuse_av2_as_av1(roots: Sequence[Path]) -> None:
    """Converting Argoverse 2 data as Argoverse 1 (the default dataset) names the fix."""
    from admbench.datasets.argoverse2.layout import looks_like_av2

    for root in roots:
        if looks_like_av2(root):
            raise AdmbenchError("this looks like Argoverse 2 (scenario_<id>.parquet folders); add --dataset av2", root)


def refuse_shared_scenarios(by_split: dict[str, Any]) -> None:
    """One AV2 scenario in two splits (a train/val mix-up) would train on what it validates on: refuse,
    naming both folders."""
    seen: dict[int, Path] = {}
    for source in by_split.values():
        for sid, folder in source._index().items():
            if sid in seen:
                raise AdmbenchError(f"scenario {Path(folder).name} is in two splits: {seen[sid]} and {folder}")
            seen[sid] = Path(folder)


def plan_shards(seq_ids_by_split: dict[str, list[int]], shard_size: int,
                partition: tuple[int, int] = (0, 1)) -> tuple[dict[str, int], list[ShardTask]]:
    """Deterministic shards: per split sorted ids in chunks; partition I of P takes global shards k % P == I."""
    index, count = partition
    planned: dict[str, int] = {}
    mine: list[ShardTask] = []
    k = 0
    for split in SPLIT_ORDER:
        if split not in seq_ids_by_split:
            continue
        ids = sorted(seq_ids_by_split[split])
        chunks = [ids[i:i + shard_size] for i in range(0, len(ids), shard_size)]
        planned[split] = len(chunks)
        for j, chunk in enumerate(chunks):
            if k % count == index:
                mine.append(ShardTask(split, j, chunk))
            k += 1
    return planned, mine


MIN_PIECE = 32  # scenes: below this a piece's pickling costs more than the parallelism gains


def pieces_per_shard(num_shards: int, workers: int, shard_size: int) -> int:
    """Into how many pieces to cut each shard's conversion so that ``workers`` have work: 1 (the
    whole shard converted and written by one worker) once there are at least two shards per
    worker, else enough pieces for two tasks per worker, none smaller than :data:`MIN_PIECE`."""
    if workers < 2 or num_shards >= 2 * workers:
        return 1
    return max(1, min(-(-2 * workers // max(num_shards, 1)), shard_size // MIN_PIECE))


class _Runner:
    """Submits shard tasks (inline, or to a process pool) with a bound on tasks in flight.

    With fewer shards than twice the workers (a small dataset, or few splits), each shard's files
    are cut into :func:`pieces_per_shard` pieces converted by different workers; when all pieces
    of a shard are back, one worker writes the shard from their scenes in file order, so the files
    are those a single worker would write."""

    def __init__(self, workers: int, hdmap: Any) -> None:
        self.hdmap = hdmap
        self.out: Path | None = None
        self.options: ConvertOptions | None = None
        self.on_done: Callable[[dict[str, Any]], None] = lambda record: None
        self.pool: ProcessPoolExecutor | None = None
        self.pending: set[Future] = set()
        self.limit = workers + 1
        self.warm: list[float] = []  # when each worker finished its warm-up (perf_counter)
        self.workers = workers
        self.deferred: list[ShardTask] | None = None  # tasks held by defer(), submitted by release()
        self._starting: threading.Thread | None = None
        self._start_error: BaseException | None = None
        if workers > 1:
            # Starting a worker waits for the fork server's preload (torch: seconds), so the pool is
            # started in a thread and the parent lists the inputs meanwhile (an archive listing is a
            # full decompression pass). That thread loads the HD map once, while the fork server
            # imports, and hands the loaded cities to every worker (pickled arrays: ~0.1 s for both
            # cities against ~2 s to parse them again in each worker, after its imports).
            self._starting = threading.Thread(target=self._start_pool, args=(workers, hdmap), daemon=True,
                                              name="admbench-convert-pool")
            self._starting.start()

    def _start_pool(self, workers: int, hdmap: Any) -> None:
        try:
            context = _mp_context()
            if context.get_start_method() == "forkserver":
                from multiprocessing import forkserver

                forkserver.ensure_running()  # its preload runs while this thread loads the map
            cities = hdmap.load_all() if hdmap is not None else None
            pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                                       initargs=(hdmap, cities))
            self.pool = pool
            self.pending = {pool.submit(_load_maps) for _ in range(workers)}  # one warm-up per worker
            for fut in self.pending:
                fut.add_done_callback(lambda _: self.warm.append(time.perf_counter()))
        except BaseException as exc:  # re-raised by _ready in the parent's thread
            self._start_error = exc

    def _ready(self) -> None:
        """Wait until the pool is started (a no-op without one)."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        if self._start_error is not None:
            error, self._start_error = self._start_error, None
            raise error

    def bind(self, out: Path, options: ConvertOptions, on_done: Callable[[dict[str, Any]], None],
             pieces: int = 1) -> None:
        self.out, self.options, self.on_done, self.pieces = out, options, on_done, pieces
        self.parts: dict[tuple[str, int], list[Any]] = {}  # shard -> its pieces' results (None: not back)
        self.piece_of: dict[Future, tuple[ShardTask, int]] = {}

    def defer(self) -> None:
        """Hold the tasks submitted from now on until :meth:`release` (only when their files are
        already in memory: holding them costs nothing then)."""
        self.deferred = []

    def release(self) -> None:
        """Submit the held tasks, the largest first (longest-processing-time order): the last tasks
        to finish are then the small ones, and the workers finish together. The files of the tasks,
        and so the shards, do not depend on the order."""
        held, self.deferred = self.deferred or [], None
        held.sort(key=lambda t: len(t.files), reverse=True)  # stable: equal sizes keep their order
        while held:  # popped as submitted: a task's files leave the parent once its worker has them
            self.submit(held.pop(0))

    def submit(self, task: ShardTask) -> None:
        if self.deferred is not None:
            self.deferred.append(task)
            return
        self._ready()
        if self.pool is None:
            self.on_done(convert_shard(task, self.out, self.options, self.hdmap))
            return
        n = min(self.pieces, len(task.files))
        if n <= 1:
            self._submit(convert_shard, task, self.out, self.options)
            return
        cuts = [len(task.files) * i // n for i in range(n + 1)]
        self.parts[(task.split, task.index)] = [None] * n
        for i in range(n):
            piece = ShardTask(task.split, task.index, task.seq_ids, task.files[cuts[i]:cuts[i + 1]])
            self.piece_of[self._submit(convert_files, piece, self.options)] = (task, i)
        task.files = []

    def _submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        while len(self.pending) >= self.limit:
            self._drain(FIRST_COMPLETED)
        fut = self.pool.submit(fn, *args)
        self.pending.add(fut)
        return fut

    def _drain(self, how: str) -> None:
        done, self.pending = wait(self.pending, return_when=how)
        for fut in done:
            try:
                result = fut.result()  # re-raises a worker's AdmbenchError
            except BrokenProcessPool as exc:
                raise AdmbenchError("a conversion worker died (killed, or out of memory); rerun to resume") from exc
            if fut in self.piece_of:
                self._piece_done(*self.piece_of.pop(fut), result)
            elif result is not None:  # None: a warm-up
                self.on_done(result)

    def _piece_done(self, task: ShardTask, i: int, result: tuple[list[Any], list[dict]]) -> None:
        parts = self.parts[(task.split, task.index)]
        parts[i] = result
        if all(p is not None for p in parts):
            del self.parts[(task.split, task.index)]
            scenes = [s for p in parts for s in p[0]]
            errors = [e for p in parts for e in p[1]]
            self.pending.add(self.pool.submit(write_shard, task, scenes, errors, self.out, self.options))

    def finish(self) -> None:
        self._ready()
        if self.pool is not None:
            while self.pending:
                self._drain(FIRST_COMPLETED)

    def close(self) -> None:
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


def _mp_context() -> multiprocessing.context.BaseContext:
    """forkserver where available (workers fork from a clean, preloaded server: fast, thread-safe), else spawn."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["admbench.convert.convert", "admbench.datasets.argoverse1.csv_reader",
                                    "admbench.datasets.argoverse2.load",
                                    "admbench.scene.frames", "admbench.shards.parquet",
                                    "admbench.shards.mcap"])
        return ctx
    return multiprocessing.get_context("spawn")


def _stream_split(source: Any, tasks: list[ShardTask], runner: _Runner, buffer_bytes: int) -> None:
    """Stream one split's files into shard buffers, submitting each shard once complete; loop
    over passes while some shards had to be left out because the buffer was full."""
    todo = list(tasks)
    while todo:
        shard_of = {sid: t for t in todo for sid in t.seq_ids}
        active: set[int] = set()  # id() of tasks accepting files this pass
        tainted: set[int] = set()  # tasks that lost a file this pass
        submitted: set[int] = set()
        held = 0
        for f in source.iter_files(set(shard_of)):
            task = shard_of.get(f.seq_id)
            if task is None:
                continue
            key = id(task)
            if key not in active:
                if key in tainted or (held + len(f.data) > buffer_bytes and active):
                    tainted.add(key)
                    continue
                active.add(key)
            task.files.append(f)
            task.nbytes += len(f.data)
            held += len(f.data)
            if len(task.files) == len(task.seq_ids):
                task.files.sort(key=lambda x: x.seq_id)
                active.discard(key)
                submitted.add(key)
                held -= task.nbytes
                files, task.files, task.nbytes = task.files, [], 0  # the buffer goes with the submitted copy
                runner.submit(ShardTask(task.split, task.index, task.seq_ids, files))
        incomplete = [t for t in todo if id(t) not in submitted and id(t) not in tainted]
        if incomplete:
            t = incomplete[0]
            got = {f.seq_id for f in t.files}
            lost = [s for s in t.seq_ids if s not in got]
            raise AdmbenchError(f"split {t.split}: scene(s) {lost[:5]} were listed but their files could not be "
                                "read back (source changed or truncated?)")
        todo = [t for t in todo if id(t) in tainted]
        for t in todo:
            t.files, t.nbytes = [], 0


def convert(
    roots: Sequence[Path],
    maps: Path | None,
    out: Path,
    options: ConvertOptions | None = None,
    *,
    hdmap: Any = None,
    timings: dict[str, float] | None = None,
) -> dict[str, Any]:
    """Convert Argoverse 1 (``options.dataset`` av2: Argoverse 2) scenes under ``roots`` to shards in
    ``out``; return the manifest written. Argoverse 2 takes no ``maps`` (None).

    ``options.partition`` of ``num_partitions`` converts every P-th shard starting at I and writes
    ``manifest.part-I-of-P.json`` (combine with :func:`merge`); otherwise ``manifest.json``.
    ``hdmap`` reuses an already opened :class:`~admbench.maps.hdmap.HDMap` of ``maps`` (tests,
    benchmarks). Errors in ``options`` name the field (:class:`~admbench.errors.OptionError`).
    ``timings``, if given, receives ``seconds`` (the whole call) and ``startup_seconds`` (until
    every worker was ready: process start, imports, map loading; 0 without a pool), so that a
    benchmark can state the steady rate beside the wall clock.
    """
    from admbench.core.lock import output_lock

    options = options or ConvertOptions()
    options.check()
    # partitions may share one --out (each writes only its own shards and manifest): one lock each
    key = "" if options.num_partitions == 1 else f"part-{options.partition}-of-{options.num_partitions}"
    with output_lock(out, "admbench convert", key=key):
        return _convert(roots, maps, Path(out), options, hdmap=hdmap, timings=timings)


def _convert(roots: Sequence[Path], maps: Path | None, out: Path, options: ConvertOptions, *, hdmap: Any,
             timings: dict[str, float] | None) -> dict[str, Any]:
    """:func:`convert` once its output lock is held."""
    from admbench.scene.spec import dataset_spec

    flags = resume_flags(options)
    options = replace(options, dataset=dataset_spec(options.dataset).name)
    dataset = options.dataset
    workers, shard_size, on_error, limit = options.workers, options.shard_size, options.on_error, options.limit
    overwrite, progress, buffer_bytes = options.overwrite, options.progress, options.buffer_bytes
    partition = (options.partition, options.num_partitions)
    formats = tuple(f for f in FORMATS if f in options.formats)
    roots = [Path(r) for r in roots]
    for r in roots:
        if not r.exists():
            raise AdmbenchError("no such file or directory", r)
    out = Path(out)
    wanted = normalise_splits(options.splits)
    if dataset == "argoverse2":
        from admbench.datasets.argoverse2.layout import discover_av2_sources

        if maps is not None:
            raise AdmbenchError("Argoverse 2 scenarios carry their own maps: drop --maps")
        sources: dict[str, Any] = discover_av2_sources(roots, wanted)
    else:
        from admbench.datasets.argoverse1.sources import discover_sources

        refuse_av2_as_av1(roots)
        if maps is None:
            raise AdmbenchError("Argoverse 1 conversion needs --maps (the map_files directory)")
        maps = Path(maps)
        if not maps.is_dir():
            raise AdmbenchError("map directory not found", maps)
        sources = discover_sources(roots, wanted)
    by_split = {canonical_split(k): v for k, v in sources.items()}
    if wanted is not None:
        missing = [s for s in wanted if s not in by_split]
        if missing:
            raise AdmbenchError(f"split(s) {', '.join(missing)} not found under {', '.join(map(str, roots))}")
    if not by_split:
        raise AdmbenchError(f"no {dataset} split found under {', '.join(map(str, roots))}")
    options = replace(options, splits=tuple(s for s in SPLIT_ORDER if s in by_split), formats=formats)
    inputs = {"roots": [str(r.resolve()) for r in roots], "maps": None if maps is None else str(maps.resolve())}
    started = time.perf_counter()
    if dataset == "argoverse2":
        hdmap = None
    elif hdmap is None:
        from admbench.maps.hdmap import HDMap

        hdmap = HDMap(maps)
    runner = _Runner(workers, hdmap)
    try:
        seq_ids = {}
        listings: dict[str, dict[str, Any]] = {}
        keep_bytes = options.listing_keep_bytes
        for split, source in by_split.items():
            ids, listings[split] = _listing(out, split, source, keep_bytes)
            keep_bytes -= getattr(source, "kept_bytes", 0)
            if len(set(ids)) != len(ids):
                raise AdmbenchError(f"split {split}: the inputs hold the same seq id more than once")
            seq_ids[split] = ids
        if dataset == "argoverse2":
            refuse_shared_scenarios(by_split)
        if limit is not None:
            left = limit
            for split in list(seq_ids):
                seq_ids[split] = sorted(seq_ids[split])[:max(left, 0)]
                left -= len(seq_ids[split])
            seq_ids = {k: v for k, v in seq_ids.items() if v}
            options = replace(options, splits=tuple(seq_ids))
        _prepare_out(out, options, inputs, overwrite, flags)
        for split, listing in listings.items():
            if listing:  # a fresh listing (none saved, or the archive changed)
                atomic_write_json(_listing_path(out, split), listing)
        planned, mine = plan_shards(seq_ids, shard_size, partition)

        done: dict[tuple[str, int], dict[str, Any]] = {}
        todo: list[ShardTask] = []
        for task in mine:
            side = sidecar_path(out, task.split, task.index)
            record = read_json(side) if side.is_file() else None
            if (record is not None and record.get("seq_ids") is not None
                    and sorted(record["seq_ids"] + [e["seq_id"] for e in record.get("errors", [])]) == task.seq_ids
                    and not (on_error == "fail" and record.get("errors"))
                    and sidecar_is_valid(out, record, formats)):
                done[(task.split, task.index)] = record
            else:
                todo.append(task)
        _clean_tmp(out, todo)

        from admbench.core.progress import progress_bar

        total = sum(len(t.seq_ids) for t in todo)
        bar = progress_bar(total, "convert", unit="scene", show=progress)

        def on_done(record: dict[str, Any]) -> None:
            done[(record["split"], record["index"])] = record
            bar.update(record["num_scenes"] + len(record["errors"]))

        runner.bind(out, options, on_done, pieces_per_shard(len(todo), workers, shard_size))
        if workers > 1 and all(getattr(by_split[s], "holds_files", False) for s in options.splits):
            runner.defer()  # every split's files are in memory or are references: order the tasks freely
        try:
            for split in options.splits:
                split_tasks = [t for t in todo if t.split == split]
                if split_tasks:
                    _stream_split(by_split[split], split_tasks, runner, buffer_bytes)
            runner.release()
            runner.finish()
        finally:
            bar.close()
        elapsed = time.perf_counter() - started
        if timings is not None:
            timings["seconds"] = elapsed
            timings["startup_seconds"] = max(runner.warm) - started if runner.warm else 0.0
        return _write_manifest(out, options, inputs, planned, mine, done, partition, workers, elapsed)
    finally:
        runner.close()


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


__all__ = ["FORMAT_SUFFIX", "ConvertOptions", "convert", "convert_files", "convert_scene", "convert_shard", "merge",
           "normalise_splits", "plan_shards", "scene_stages"]
