"""The conversion job: raw sources -> planned shards -> the pool -> manifest, under the output lock."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from admbench.convert.options import (
    FORMATS,
    SPLIT_ORDER,
    ConvertOptions,
    ShardTask,
    normalise_splits,
    resume_flags,
)
from admbench.convert.plan import pieces_per_shard, plan_shards
from admbench.convert.pool import _Runner
from admbench.convert.resume import _clean_tmp, _listing, _listing_path, _prepare_out
from admbench.convert.stream import _stream_split
from admbench.convert.write import _write_manifest
from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError
from admbench.scene.splits import canonical_split
from admbench.shards.manifest import (
    atomic_write_json,
    read_json,
    sidecar_is_valid,
    sidecar_path,
)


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
    flags = resume_flags(options)
    adapter = get_dataset(options.dataset)
    options = replace(options, dataset=adapter.name)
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
    maps = adapter.check_inputs(roots, maps)
    sources = adapter.discover_sources(roots, wanted)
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
    if adapter.maps_in_scenes:
        hdmap = None
    elif hdmap is None:
        hdmap = adapter.conversion_map(maps)
    runner = _Runner(workers, hdmap)
    try:
        seq_ids = {}
        listings: dict[str, dict[str, Any]] = {}
        for split, source in by_split.items():
            ids, listings[split] = _listing(out, split, source)
            if len(set(ids)) != len(ids):
                raise AdmbenchError(f"split {split}: the inputs hold the same seq id more than once")
            seq_ids[split] = ids
        adapter.check_sources(by_split)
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
            runner.defer()  # every split's files are references (AV2 folders): order the tasks freely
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
