"""``admbench synth``: a synthetic Argoverse 1 root (maps + forecasting CSVs) made from a seed.

The embedded default every demo and most tests run on. It is laid out exactly like a real
Argoverse 1 root, so every reader sees the same files it would see on the real data::

    <out>/map_files/        the six official files of PIT_10314 and of MIA_10316 (12 files)
    <out>/train/data/<seq_id>.csv     50 timestamps
    <out>/val/data/<seq_id>.csv       50 timestamps
    <out>/test_obs/data/<seq_id>.csv  the first 20 timestamps only

With ``fmt="av2"`` (``admbench synth --format av2``) the same city is written as an Argoverse 2
root instead, 110 steps at 10 Hz per scenario (:mod:`.av2files`)::

    <out>/train/<scenario_id>/scenario_<scenario_id>.parquet + log_map_archive_<scenario_id>.json
    <out>/val/<scenario_id>/...
    <out>/test/<scenario_id>/...      the first 50 steps only

Modules: :mod:`.network` (road graph), :mod:`.traffic` (routes and actor kinematics),
:mod:`.mapfiles` and :mod:`.csvfiles` (the AV1 on-disk formats), :mod:`.av2files` (AV2's). The
output is a pure function of (format, scenes, seed, split fractions): the same arguments give
byte-identical files.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from admbench.core.atomic import make_dirs, os_error
from admbench.datasets.synth.csvfiles import batch_csv_texts, write_scene_files
from admbench.datasets.synth.mapfiles import write_map_files
from admbench.datasets.synth.routes import AV2_ROUTES, route_library
from admbench.datasets.synth.traffic import NUM_STEPS, simulate_batch
from admbench.errors import AdmbenchError
from admbench.scene.contract import NUM_HISTORY
from admbench.scene.spec import ARGOVERSE2
from admbench.scene.splits import split_name

SPLITS = ("train", "val", "test_obs")
CITIES = ("PIT", "MIA")
BATCH = 512  # scenes simulated together (fixed: it is part of what the seed means)
OBS_STEPS = NUM_HISTORY  # test_obs keeps the observed timestamps only
FORMATS = ("av1", "av2")

__all__ = ["write_synthetic_root", "split_counts", "CITIES", "SPLITS"]


def split_counts(scenes: int, split_fractions: tuple[float, float, float]) -> dict[str, int]:
    """Scenes per split: val and test_obs are rounded from their fractions, train takes the rest."""
    if scenes < 1:
        raise AdmbenchError(f"--scenes must be at least 1, got {scenes}")
    fr = tuple(float(f) for f in split_fractions)
    if len(fr) != 3 or min(fr) < 0 or sum(fr) <= 0:
        raise AdmbenchError(f"split fractions must be three non-negative numbers, got {split_fractions}")
    total = sum(fr)
    n_val = int(round(scenes * fr[1] / total))
    n_test = int(round(scenes * fr[2] / total))
    n_val = min(n_val, scenes)
    n_test = min(n_test, scenes - n_val)
    return {"train": scenes - n_val - n_test, "val": n_val, "test_obs": n_test}


def _prepare_target(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise AdmbenchError("exists and is not a directory", out)
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise AdmbenchError("directory is not empty (pass --overwrite to replace it)", out)


def _write_batch(task: tuple[Path, int, str, int, int, np.ndarray, int, str, float]
                 ) -> tuple[str, int, int, int, int]:
    """Simulate and write one batch; returns (city, scenes, rows, bytes, gapped focal tracks). Runs in a
    worker too."""
    folder, seed, city, split_index, chunk, seq_ids, steps, fmt, focal_gaps = task
    city_index = CITIES.index(city)
    batch_rng = np.random.default_rng([seed, split_index, city_index, chunk])
    if fmt == "av2":
        # the gaps draw from their own stream: a run without gaps writes the same files as before
        gap_rng = np.random.default_rng([seed, split_index, city_index, chunk, 0x6A95])
        return _write_av2_batch(folder, batch_rng, city, len(seq_ids), steps, area_base=int(seq_ids[0]),
                                gap_rng=gap_rng, focal_gaps=focal_gaps)
    batch = simulate_batch(route_library(city), batch_rng, len(seq_ids))
    written = write_scene_files(folder, seq_ids, batch_csv_texts(batch, steps))
    return city, len(seq_ids), int(batch.valid[:, :steps].sum()), written, 0


def _write_av2_batch(folder: Path, rng: np.random.Generator, city: str, n: int, steps: int,
                     area_base: int, gap_rng: np.random.Generator, focal_gaps: float) -> tuple[str, int, int, int, int]:
    from admbench.datasets.synth.av2files import gap_focal_tracks, scenario_ids, write_av2_batch

    lib = route_library(city, **AV2_ROUTES)
    ids = scenario_ids(rng, n)
    batch = simulate_batch(lib, rng, n, num_steps=ARGOVERSE2.num_steps, present=ARGOVERSE2.now, uniform_time=True)
    gapped = gap_focal_tracks(batch, gap_rng, focal_gaps)
    written = write_av2_batch(folder, batch, lib, ids, steps, area_base)
    return city, n, int(batch.valid[:, :steps].sum()), written, gapped


def write_synthetic_root(
    out: Path,
    scenes: int,
    seed: int = 0,
    split_fractions: tuple[float, float, float] = (0.7, 0.2, 0.1),
    *,
    overwrite: bool = False,
    progress: bool = False,
    workers: int = 1,
    fmt: str = "av1",
    focal_gaps: float = 0.0,
) -> dict:
    """Write a complete synthetic Argoverse 1 root (``fmt="av2"``: Argoverse 2 root) at ``out``;
    returns what was written.

    ``split_fractions`` are the train / val / test_obs shares (normalised). The files depend only
    on (scenes, seed, split_fractions), not on ``workers``. Everything is written into a temporary
    sibling directory that is renamed to ``out`` only when complete, so an interrupted run leaves
    nothing half-written; a non-empty ``out`` is refused unless ``overwrite``. Returns
    ``{"root", "seed", "scenes", "splits": {split: n}, "cities": {city: n}, "rows", "bytes",
    "map_files": [names]}`` (AV2 adds ``"focal_gaps"``: how many focal tracks miss steps, drawn
    with probability ``focal_gaps`` per scene).
    """
    from admbench.core.lock import output_lock

    out = Path(out)
    if fmt not in FORMATS:
        raise AdmbenchError(f"unknown synth format {fmt!r} (expected one of {', '.join(FORMATS)})")
    with output_lock(out, "admbench synth"):
        return _write_root(out, scenes, seed, split_fractions, overwrite, progress, workers, fmt, focal_gaps)


def _write_root(out: Path, scenes: int, seed: int, split_fractions: tuple[float, float, float], overwrite: bool,
                progress: bool, workers: int, fmt: str, focal_gaps: float = 0.0) -> dict:
    """:func:`write_synthetic_root` once the lock of ``out`` is held."""
    av2 = fmt == "av2"
    if not 0.0 <= focal_gaps <= 1.0:
        raise AdmbenchError(f"--focal-gaps must be a fraction in [0, 1], got {focal_gaps}")
    if focal_gaps and not av2:
        raise AdmbenchError("--focal-gaps applies to the Argoverse 2 format only (--format av2)")
    counts = split_counts(scenes, split_fractions)
    _prepare_target(out, overwrite)
    make_dirs(out.parent)
    _remove_stale_temporaries(out)
    tmp = out.parent / f".{out.name}.synth-tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    rng = np.random.default_rng([seed, 0x5EED])
    seq_ids = rng.choice(np.arange(1, max(8 * scenes, 64) + 1), size=scenes, replace=False)
    city_of = rng.random(scenes) < 0.46  # True = PIT, about the real PIT / MIA mix
    summary: dict = {"root": str(out), "seed": seed, "scenes": scenes, "splits": counts,
                     "cities": dict.fromkeys(CITIES, 0), "rows": 0, "bytes": 0, "map_files": []}
    if av2:
        summary["format"] = "av2"
        summary["focal_gaps"] = 0
        summary["splits"] = {split_name(k): v for k, v in counts.items()}
    tasks = []
    start = 0
    for split_index, split in enumerate(SPLITS):
        ids, pit = seq_ids[start : start + counts[split]], city_of[start : start + counts[split]]
        start += counts[split]
        steps = OBS_STEPS if split == "test_obs" else NUM_STEPS
        folder = tmp / split / "data"
        if av2:  # AV2: 110 steps (test: the 50 observed), one folder per scenario under <split>/
            steps = ARGOVERSE2.num_history if split == "test_obs" else ARGOVERSE2.num_steps
            folder = tmp / split_name(split)  # AV2 folders are the shard split names (test_obs -> test)
        for city in CITIES:
            city_ids = ids[pit] if city == "PIT" else ids[~pit]
            for chunk, lo in enumerate(range(0, len(city_ids), BATCH)):
                tasks.append((folder, seed, city, split_index, chunk, city_ids[lo : lo + BATCH], steps, fmt,
                              focal_gaps))
    bar = None
    if progress:  # a bar on a terminal, a line every few seconds in a log
        from admbench.core.progress import progress_bar

        bar = progress_bar(scenes, "synth", unit="scene")
    try:
        if not av2:  # AV2 maps come with each scenario
            map_dir = tmp / "map_files"
            for city in CITIES:
                summary["map_files"] += [p.name for p in write_map_files(city, map_dir)]
        for split in SPLITS:
            (tmp / split_name(split) if av2 else tmp / split / "data").mkdir(parents=True, exist_ok=True)
        if workers > 1 and len(tasks) > 1:
            import multiprocessing

            # spawn, not fork: polars keeps a thread pool, and forked children of it can deadlock
            with multiprocessing.get_context("spawn").Pool(min(workers, len(tasks))) as pool:
                results = pool.imap(_write_batch, tasks)
                _collect(results, summary, bar)
        else:
            _collect(map(_write_batch, tasks), summary, bar)
        _publish(tmp, out)
    except OSError as exc:  # a full or read-only disk while writing the temporary tree
        shutil.rmtree(tmp, ignore_errors=True)
        raise _in_out(os_error(exc, out), tmp, out) from None
    except AdmbenchError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise _in_out(exc, tmp, out) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    return summary


def _in_out(exc: AdmbenchError, tmp: Path, out: Path) -> AdmbenchError:
    """The error named by the file's place in ``out``: the temporary tree is gone once it is reported."""
    if exc.path is None or not Path(exc.path).is_relative_to(tmp):
        return exc
    message = str(exc)[len(exc.path) + 2:]
    return AdmbenchError(message, out / Path(exc.path).relative_to(tmp))


def _collect(results, summary: dict, bar) -> None:  # noqa: ANN001 - iterator, tqdm
    for city, n, rows, written, gapped in results:
        if "focal_gaps" in summary:
            summary["focal_gaps"] += gapped
        summary["cities"][city] += n
        summary["rows"] += rows
        summary["bytes"] += written
        if bar is not None:
            bar.update(n)


def _remove_stale_temporaries(out: Path) -> None:
    """Delete temporary trees left by killed runs (their process id is no longer alive)."""
    from admbench.core.atomic import pid_alive

    for old in out.parent.glob(f".{out.name}.synth-*-*"):
        pid = old.name.rsplit("-", 1)[-1]
        if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)):
            shutil.rmtree(old, ignore_errors=True)


def _publish(tmp: Path, out: Path) -> None:
    """Move the finished tree into place (replacing an old one only after the new one is whole)."""
    from admbench.core.atomic import publish_tree

    publish_tree(tmp, out, trash=out.parent / f".{out.name}.synth-old-{os.getpid()}")
