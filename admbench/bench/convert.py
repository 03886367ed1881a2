"""``admbench bench convert``: conversion throughput beside its floor, peak memory, bytes per scene.

Runs, on the same inputs and in the same process:

1. **floor** -- the reading alone (Argoverse 1: the CSV parse, ``read_scenario``; Argoverse 2,
   ``--dataset av2``: the scenario Parquet and its map archive, ``load_scenario_folder``), fed by
   the same worker pool in shards, so the difference to (2) is what framing, map queries and
   writers cost;
2. **convert, MCAP visualisation off** and **3. on** -- the real ``convert()`` into a fresh
   temporary directory each: its wall clock (worker start-up and map loading included: that is
   what a user waits for), the start-up (until the workers' warm-up tasks returned: process
   start, imports, map loading) and the **steady rate**, scenes / (wall - start-up);
4. a **single-process stage profile** over the first scenes (read, frames, Parquet, MCAP
   off/on, ms per scene, after an untimed warm-up pass) naming where the time goes.

Peak memory is the largest sum of resident set sizes over this process and all its descendants
(workers, the fork server), sampled every 100 ms from /proc.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from admbench.datasets.registry import BUILTIN, DEFAULT, get_dataset
from admbench.errors import AdmbenchError


class TreeRSS:
    """Samples the summed RSS of this process and its descendants in a background thread, and the
    CPU seconds each of them used (the last sample of a process that exits is at most one
    interval old), so that a figure taken on a busy machine can be read as CPU cost too."""

    def __init__(self, interval: float = 0.1) -> None:
        self.interval, self.peak = interval, 0
        self.cpu: dict[int, float] = {}
        self._cpu0 = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def _descendants(root: int) -> list[int]:
        """This process and its descendants, from /proc/<pid>/task/<tid>/children (cheap: no /proc scan)."""
        out, stack = [], [root]
        while stack:
            pid = stack.pop()
            out.append(pid)
            try:
                for tid in os.listdir(f"/proc/{pid}/task"):
                    with open(f"/proc/{pid}/task/{tid}/children") as f:
                        stack += [int(c) for c in f.read().split()]
            except OSError:
                continue
        return out

    def _tree_rss(self) -> int:
        page, tick = os.sysconf("SC_PAGE_SIZE"), os.sysconf("SC_CLK_TCK")
        total = 0
        for pid in self._descendants(os.getpid()):
            try:
                with open(f"/proc/{pid}/statm") as f:
                    rss = int(f.read().split()[1]) * page
                with open(f"/proc/{pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except (OSError, IndexError, ValueError):
                continue
            total += rss
            self.cpu[pid] = (int(fields[11]) + int(fields[12])) / tick
        return total

    @property
    def cpu_seconds(self) -> float:
        return sum(self.cpu.values()) - self._cpu0

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self._tree_rss())
            self._stop.wait(self.interval)

    def __enter__(self) -> TreeRSS:
        self.peak = self._tree_rss() if os.path.isdir("/proc") else 0
        self._cpu0 = self.cpu_seconds
        if os.path.isdir("/proc"):
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        if os.path.isdir("/proc"):
            self.peak = max(self.peak, self._tree_rss())


def _parse_only(files: list[Any], split: str, dataset: str = "argoverse1") -> tuple[int, int]:
    """Read ``files`` as the converter's workers do, without framing: (scenes, raw bytes)."""
    return get_dataset(dataset).parse_only(files, split)


def _sources(roots: Sequence[Path], dataset: str) -> dict[str, Any]:
    return get_dataset(dataset).discover_sources(list(roots))


def parse_floor(roots: Sequence[Path], workers: int, limit: int | None, chunk: int,
                dataset: str = "argoverse1") -> dict[str, float]:
    """The reading alone over the same inputs, in shards of ``chunk``: scenes, raw bytes, seconds."""
    from concurrent.futures import ProcessPoolExecutor

    from admbench.convert.convert import _mp_context
    from admbench.core.workers import one_thread_per_worker

    sources = _sources(roots, dataset)
    start = time.perf_counter()
    totals = [0, 0]
    left = limit
    pool = (ProcessPoolExecutor(workers, mp_context=_mp_context(), initializer=one_thread_per_worker)
            if workers > 1 else None)
    futures: list[Any] = []

    def add(result: tuple[int, int]) -> None:
        totals[0] += result[0]
        totals[1] += result[1]

    def submit(buf: list[Any], split: str) -> None:
        if pool is None:
            add(_parse_only(buf, split, dataset))
            return
        futures.append(pool.submit(_parse_only, buf, split, dataset))
        while len(futures) > workers + 1:  # the converter's bound on work in flight
            add(futures.pop(0).result())

    try:
        for split, source in sources.items():
            ids = sorted(source.seq_ids())
            if left is not None:
                ids = ids[:left]
                left -= len(ids)
            if not ids:
                continue
            buf: list[Any] = []
            for f in source.iter_files(set(ids)):
                buf.append(f)
                if len(buf) == chunk:
                    submit(buf, split)
                    buf = []
            if buf:
                submit(buf, split)
        for fut in futures:
            add(fut.result())
    finally:
        if pool is not None:
            pool.shutdown()
    scenes, nbytes = totals
    return {"scenes": scenes, "bytes": nbytes, "seconds": time.perf_counter() - start}


def stage_profile(roots: Sequence[Path], maps: Path | None, count: int,
                  dataset: str = "argoverse1", warmup: int = 8) -> dict[str, float]:
    """Milliseconds per scene of each stage, in this process, over the first ``count`` scenes
    (Argoverse 2: ``parse_ms`` is the scenario Parquet, ``map_ms`` its map archive).

    The first ``warmup`` scenes go through every stage once untimed before: a stage's first calls
    in a process pay one-off costs (lazy imports, first kernels, caches) that a worker pays once,
    not per scene, and a cold pass charged them to the per-scene figures (docs/convert.md)."""
    files = []
    for split, source in _sources(roots, dataset).items():
        for f in source.iter_files(set(sorted(source.seq_ids())[: count - len(files)])):
            files.append((split, f))
        if len(files) >= count:
            break
    hdmap, loaded = None, {}
    if not get_dataset(dataset).maps_in_scenes:
        hdmap = get_dataset(dataset).conversion_map(maps)
        t = time.perf_counter()
        hdmap.load_all()
        loaded = {"map_load_s": time.perf_counter() - t}
    _stage_pass(files[:warmup], dataset, hdmap)
    return {**_stage_pass(files, dataset, hdmap), **loaded}


def _stage_pass(files: list[tuple[str, Any]], dataset: str, hdmap: Any) -> dict[str, float]:
    """One timed pass of ``files`` through read, frames, validation and both writers."""
    from admbench.scene.frames import build_scene
    from admbench.shards.mcap import write_mcap_shard
    from admbench.shards.parquet import write_parquet_shard

    out, raws = _read_stages(files, dataset, hdmap)
    t = time.perf_counter()
    scenes = [build_scene(raw, city_map, split) for split, raw, city_map in raws]
    out["frames_ms"] = (time.perf_counter() - t) / len(files) * 1e3
    t = time.perf_counter()
    for s in scenes:
        s.validate()
    out["validate_ms"] = (time.perf_counter() - t) / len(files) * 1e3
    with tempfile.TemporaryDirectory(prefix="admbench-bench-") as tmp:
        t = time.perf_counter()
        write_parquet_shard(scenes, Path(tmp) / "s.parquet")
        out["parquet_ms"] = (time.perf_counter() - t) / len(files) * 1e3
        for viz in (False, True):
            t = time.perf_counter()
            write_mcap_shard(scenes, Path(tmp) / "s.mcap", visualise=viz)
            out[f"mcap_{'viz' if viz else 'noviz'}_ms"] = (time.perf_counter() - t) / len(files) * 1e3
    out["scenes"] = len(files)
    return out


def _read_stages(files: list[tuple[str, Any]], dataset: str,
                 hdmap: Any) -> tuple[dict[str, float], list[tuple[str, Any, Any]]]:
    """The converter's own read stages (:func:`~admbench.convert.convert.scene_stages` up to the
    framing), each timed over all files: (ms per scene, [(split, raw scene, its map)]).
    ``parse_ms`` is the CSV parse (AV1) or the scenario Parquet (AV2), ``map_ms`` the map archive."""
    from admbench.convert.convert import scene_stages
    from admbench.scene.contract import RADIUS

    stages = {split: scene_stages(split=split, hdmap=hdmap, radius=RADIUS, dataset=dataset)[:-1]
              for split in {split for split, _ in files}}
    results: list[Any] = [None] * len(files)
    out = {}
    for n, name in enumerate(("parse_ms", "map_ms")[:len(next(iter(stages.values())))]):
        t = time.perf_counter()
        results = [stages[split][n](f, r) for (split, f), r in zip(files, results)]
        out[name] = (time.perf_counter() - t) / len(files) * 1e3
    return out, [(split, raw, city_map) for (split, _), (raw, city_map) in zip(files, results)]


def _bytes(manifest: dict[str, Any], fmt: str) -> int:
    return sum(sh["files"][fmt]["bytes"] for s in manifest["splits"].values() for sh in s["shards"]
               if fmt in sh["files"])


def run_bench(roots: Sequence[Path], maps: Path | None, workers: int, limit: int | None, shard_size: int,
              profile_scenes: int = 200, dataset: str = "argoverse1") -> dict[str, Any]:
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.core.provenance import machine_description

    result: dict[str, Any] = {"workers": workers, "shard_size": shard_size, "dataset": dataset,
                              "load_average_before": os.getloadavg()}
    with TreeRSS() as mem:
        floor = parse_floor(roots, workers, limit, shard_size, dataset)
    floor["peak_rss"], floor["cpu_seconds"] = mem.peak, mem.cpu_seconds
    result["floor"] = floor
    for viz in (False, True):
        timings: dict[str, float] = {}
        with tempfile.TemporaryDirectory(prefix="admbench-bench-") as tmp, TreeRSS() as mem:
            t = time.perf_counter()
            opts = ConvertOptions(workers=workers, shard_size=shard_size, mcap_viz=viz, limit=limit, progress=False,
                                  dataset=dataset)
            manifest = convert(list(roots), maps, Path(tmp) / "out", opts, timings=timings)
            seconds = time.perf_counter() - t
        scenes = sum(s["num_scenes"] for s in manifest["splits"].values())
        result["viz_on" if viz else "viz_off"] = {
            "scenes": scenes, "seconds": seconds, "peak_rss": mem.peak, "cpu_seconds": mem.cpu_seconds,
            "startup_seconds": timings["startup_seconds"] + seconds - timings["seconds"],
            "parquet_bytes": _bytes(manifest, "parquet"), "mcap_bytes": _bytes(manifest, "mcap"),
        }
    result["profile"] = stage_profile(roots, maps, profile_scenes, dataset)
    result["load_average_after"] = os.getloadavg()
    result["machine"] = machine_description()  # last: it imports torch, which would inflate the RSS figures
    return result


def format_report(r: dict[str, Any], command: str) -> str:
    floor = r["floor"]
    raw_per = floor["bytes"] / max(floor["scenes"], 1)
    adapter = get_dataset(r.get("dataset", DEFAULT))
    raw, floor_label = adapter.raw_kind, f"floor: {adapter.reading} alone"
    av2 = adapter.maps_in_scenes  # a map archive read per scene, no HD map loaded per process
    lines = [f"admbench bench convert  ({command})",
             "machine: " + ", ".join(f"{k}={v}" for k, v in r["machine"].items()),
             f"dataset={r.get('dataset', 'argoverse1')} workers={r['workers']} shard_size={r['shard_size']} "
             "load average before " + "/".join(f"{x:.2f}" for x in r["load_average_before"]) + ", after "
             + "/".join(f"{x:.2f}" for x in r["load_average_after"]),
             "",
             f"{'run':<28}{'scenes':>8}{'seconds':>9}{'scenes/s':>10}{'start-up s':>12}{'steady/s':>10}"
             f"{raw + ' MB/s':>10}{'peak RSS MB':>13}{'CPU s':>8}{'CPU ms/scene':>14}",
             f"{floor_label:<28}{floor['scenes']:>8}{floor['seconds']:>9.2f}"
             f"{floor['scenes'] / floor['seconds']:>10.1f}{'':>12}{'':>10}{floor['bytes'] / 1e6 / floor['seconds']:>10.1f}"
             f"{floor['peak_rss'] / 1e6:>13.0f}{floor['cpu_seconds']:>8.1f}"
             f"{floor['cpu_seconds'] / floor['scenes'] * 1e3:>14.2f}"]
    for key, label in (("viz_off", "convert, MCAP viz off"), ("viz_on", "convert, MCAP viz on")):
        c = r[key]
        steady = c["scenes"] / max(c["seconds"] - c["startup_seconds"], 1e-9)
        lines.append(f"{label:<28}{c['scenes']:>8}{c['seconds']:>9.2f}{c['scenes'] / c['seconds']:>10.1f}"
                     f"{c['startup_seconds']:>12.2f}{steady:>10.1f}"
                     f"{floor['bytes'] / 1e6 / c['seconds']:>10.1f}{c['peak_rss'] / 1e6:>13.0f}"
                     f"{c['cpu_seconds']:>8.1f}{c['cpu_seconds'] / c['scenes'] * 1e3:>14.2f}")
    off, on = r["viz_off"], r["viz_on"]
    lines += ["",
              f"bytes per scene: raw {raw} {raw_per:,.0f}; Parquet {off['parquet_bytes'] / off['scenes']:,.0f} "
              f"({off['parquet_bytes'] / floor['bytes']:.3f}x raw); MCAP viz off "
              f"{off['mcap_bytes'] / off['scenes']:,.0f} ({off['mcap_bytes'] / floor['bytes']:.3f}x); "
              f"MCAP viz on {on['mcap_bytes'] / on['scenes']:,.0f} ({on['mcap_bytes'] / floor['bytes']:.3f}x)"]
    p = r["profile"]
    read = (f"scenario Parquet {p['parse_ms']:.2f}, map archive {p['map_ms']:.2f}" if av2
            else f"parse {p['parse_ms']:.2f}")
    tail = "" if av2 else f"; map load (both cities) {p['map_load_s']:.2f} s per process"
    lines += [f"stage profile (1 process, {p['scenes']} scenes, ms/scene): {read}, "
              f"frames {p['frames_ms']:.2f}, validate {p['validate_ms']:.2f}, Parquet {p['parquet_ms']:.2f}, "
              f"MCAP viz off {p['mcap_noviz_ms']:.2f}, MCAP viz on {p['mcap_viz_ms']:.2f}" + tail,
              "steady/s = scenes / (seconds - start-up); start-up = until the workers' warm-up returned "
              "(process start, imports" + ("" if av2 else ", HD map") + ")"]
    return "\n".join(lines)


@click.command("convert")
@click.option("--root", "roots", multiple=True, required=True, type=click.Path(exists=True, path_type=Path),
              help="Argoverse 1 root or archives; with --dataset av2 an Argoverse 2 root (repeatable).")
@click.option("--maps", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="map_files directory (Argoverse 1 only).")
@click.option("--dataset", type=click.Choice([d.alias for d in BUILTIN]), default=get_dataset(DEFAULT).alias,
              show_default=True)
@click.option("--workers", type=int, default=2, show_default=True)
@click.option("--limit", type=int, default=None, help="Only the first N scenes (sorted ids, splits in order).")
@click.option("--shard-size", type=int, default=256, show_default=True)
@click.option("--profile-scenes", type=int, default=200, show_default=True)
def command(roots: tuple[Path, ...], maps: Path | None, dataset: str, workers: int, limit: int | None,
            shard_size: int, profile_scenes: int) -> None:
    """Convert throughput (MCAP viz off and on; wall clock, start-up, steady rate) beside the
    reading floor, memory, bytes per scene."""
    if workers < 1:
        raise AdmbenchError("--workers must be at least 1")
    adapter = get_dataset(dataset)
    if not adapter.maps_in_scenes and maps is None:
        raise AdmbenchError(f"bench convert needs --maps for {adapter.title} (--dataset av2 takes none)")
    if adapter.maps_in_scenes and maps is not None:
        raise AdmbenchError(f"{adapter.title} scenarios carry their own maps: drop --maps")
    cmd = (f"admbench bench convert {' '.join('--root ' + str(r) for r in roots)}"
           + (f" --maps {maps}" if maps else " --dataset av2") + f" --workers {workers}"
           f" --shard-size {shard_size}" + (f" --limit {limit}" if limit else ""))
    name = adapter.name
    result = run_bench(roots, maps, workers, limit, shard_size, profile_scenes, name)
    click.echo(format_report(result, cmd))
