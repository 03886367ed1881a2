"""``admbench bench loader``: Parquet shards -> Batch throughput, beside its floor, in one run.

Measured on the same shards, one after the other, single-threaded by default (``--threads``
sets both pyarrow's and torch's thread pools), so the figures are per core:

1. **floor** -- ``pyarrow.parquet.read_table`` of every shard of the split, of the columns the
   loader reads (``BATCH_COLUMNS``), nothing else: the zstd + byte-stream-split + list decoding
   that any reader of those columns pays (and, for reference, the same with all columns);
2. **streaming** -- ``SceneLoader(cache=False)``, one epoch: read, decode to flat columns
   (x, y and lane-actor vectors reconstructed), vectorised gathers into Batch tensors;
3. **cached, first epoch** -- the same with the decode-once cache being filled;
4. **cached, later epoch** -- batches from the cache only: what every training epoch after the
   first costs;
5. **the shard check** -- decoding each shard's loader columns read unverified by path, beside the
   same read as :class:`~admbench.shards.shardset.ShardSet` does it the first time in a process
   (every byte read, sha256 checked, parsed from that buffer), interleaved shard by shard: their
   ratio is what verification costs (later reads of an unchanged shard are not checked again).

Each row is the best of ``--repeat`` runs (timing noise on a shared machine only ever slows a run
down). Scenes/s and MB/s (Parquet bytes on disk per second) for each, peak RSS of this process
(``resource.getrusage``), and the machine (``admbench.core.provenance.machine_description()``).
"""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path

import click


def _timed(fn, repeat: int = 1) -> tuple[float, int]:
    """Best wall time of ``repeat`` calls of ``fn`` (which returns a scene count)."""
    best, n = float("inf"), 0
    for _ in range(repeat):
        start = time.perf_counter()
        n = fn()
        best = min(best, time.perf_counter() - start)
    return best, n


def _check_cost(shardset, split: str, repeat: int, nbytes: int) -> dict[str, dict[str, float]]:
    """Decoding each shard's loader columns read unverified by path, beside the same read as
    ShardSet does it the first time in a process (all bytes read, sha256 checked, parsed from the
    buffer), interleaved shard by shard (order alternating) so that load on the machine hits both
    alike; the ratio of the two is what the check costs. Times are means of ``repeat`` passes."""
    from admbench.shards.arrow_decode import decode_table
    from admbench.shards.arrow_schema import BATCH_COLUMNS
    from admbench.shards.parquet import read_parquet_table
    from admbench.shards.shardset import forget_verified

    def unverified(shard) -> None:
        path = shard.file("parquet").path
        decode_table(read_parquet_table(path, None, BATCH_COLUMNS), str(path), False)

    def first_read(shard) -> None:
        forget_verified()
        decode_table(shardset.read_table(shard, columns=BATCH_COLUMNS), "bench", False)

    arms = {"decode, unverified read": unverified, "decode, verified 1st read": first_read}
    seconds = dict.fromkeys(arms, 0.0)
    shards = shardset.split(split).shards
    for r in range(repeat):
        for k, shard in enumerate(shards):
            for name in (list(arms) if (r + k) % 2 == 0 else list(arms)[::-1]):
                start = time.perf_counter()
                arms[name](shard)
                seconds[name] += time.perf_counter() - start
    forget_verified()
    scenes = sum(s.num_scenes for s in shards)
    per_pass = {name: t / repeat for name, t in seconds.items()}
    return {name: {"seconds": t, "scenes": scenes, "scenes_per_s": scenes / t, "mb_per_s": nbytes / 1e6 / t}
            for name, t in per_pass.items()}


def run_loader_bench(shards: Path, split: str = "train", batch_size: int = 32, threads: int = 1,
                     shuffle: bool = True, repeat: int = 3) -> dict:
    """Run the four measurements and return them as a dict (see the module docstring)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    import torch

    from admbench.core.provenance import machine_description, provenance
    from admbench.data.reader import SceneLoader
    from admbench.shards.arrow_schema import BATCH_COLUMNS
    from admbench.shards.shardset import ShardSet

    pa.set_cpu_count(threads)
    pa.set_io_thread_count(threads)
    torch.set_num_threads(threads)
    shardset = ShardSet.open(shards)
    paths = shardset.paths(split)
    nbytes = sum(p.stat().st_size for p in paths)

    def floor(columns: list[str] | None = BATCH_COLUMNS) -> int:
        return sum(pq.read_table(p, columns=columns, use_threads=threads > 1).num_rows for p in paths)

    def epoch(loader: SceneLoader, e: int) -> int:
        loader.set_epoch(e)
        return sum(b.num_scenes for b in loader)

    floor(None)  # warm the page cache so that every row below reads from memory alike
    rows: dict[str, dict[str, float]] = {}

    def record(name: str, seconds: float, scenes: int) -> None:
        rows[name] = {"seconds": seconds, "scenes": scenes, "scenes_per_s": scenes / seconds,
                      "mb_per_s": nbytes / 1e6 / seconds}

    total = SceneLoader(shards, split, batch_size, cache=False).num_scenes_total
    record("floor: pyarrow read_table", *_timed(floor, repeat))
    record("(read_table, all columns)", *_timed(lambda: floor(None), repeat))
    streaming = SceneLoader(shards, split, batch_size, shuffle=shuffle, cache=False)
    record("streaming (cache off)", *_timed(lambda: epoch(streaming, 0), repeat))
    loaders: list[SceneLoader] = []

    def first_epoch() -> int:
        loaders[:] = [SceneLoader(shards, split, batch_size, shuffle=shuffle, cache=True)]
        return epoch(loaders[0], 0)

    record("cached, first epoch", *_timed(first_epoch, repeat))
    record("cached, later epoch", *_timed(lambda: epoch(loaders[0], 1), repeat))
    rows.update(_check_cost(shardset, split, repeat, nbytes))
    return {
        "shards": str(shards), "split": split, "num_shards": len(paths), "num_scenes": total,
        "parquet_bytes": nbytes, "bytes_per_scene": nbytes / max(total, 1), "batch_size": batch_size,
        "threads": threads, "shuffle": shuffle, "repeat": repeat, "results": rows,
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "machine": machine_description(), **provenance(),
    }


def format_report(report: dict) -> str:
    lines = [f"loader benchmark: {report['num_scenes']} {report['split']} scenes in {report['num_shards']} "
             f"shard(s), {report['parquet_bytes'] / 1e6:.1f} MB Parquet "
             f"({report['bytes_per_scene'] / 1e3:.1f} kB/scene), batch {report['batch_size']}, "
             f"{report['threads']} thread(s), best of {report['repeat']}"
             + (f", load average {report['load_average'][0]:.1f}" if report.get("load_average") else "")]
    floor = report["results"]["floor: pyarrow read_table"]["scenes_per_s"]
    for name, r in report["results"].items():
        lines.append(f"  {name:28s} {r['scenes_per_s']:9.0f} scenes/s  {r['mb_per_s']:8.1f} MB/s  "
                     f"{r['scenes_per_s'] / floor:5.2f}x floor")
    res = report["results"]
    if "decode, verified 1st read" in res:
        extra = res["decode, verified 1st read"]["seconds"] / res["decode, unverified read"]["seconds"] - 1
        per_scene = (res["decode, verified 1st read"]["seconds"] - res["decode, unverified read"]["seconds"]) \
            / res["decode, unverified read"]["scenes"] * 1e3
        lines.append(f"  shard check (size + sha256, first read in a process; interleaved): {extra:+.1%} of a decode, "
                     f"{per_scene:.3f} ms/scene")
    lines.append(f"  peak RSS {report['peak_rss_mb']:.0f} MB")
    m = report["machine"]
    lines.append("  machine: " + ", ".join(f"{k}={v}" for k, v in m.items()))
    lines.append(f"  admbench {report['admbench_version']} ({report['git_revision']})")
    return "\n".join(lines)


@click.command("loader")
@click.option("--shards", type=click.Path(path_type=Path), required=True, help="Shard directory (O/).")
@click.option("--split", default="train", show_default=True, help="Split to read.")
@click.option("--batch-size", type=int, default=32, show_default=True)
@click.option("--threads", type=int, default=1, show_default=True, help="pyarrow + torch threads.")
@click.option("--shuffle/--no-shuffle", default=True, show_default=True)
@click.option("--repeat", type=int, default=3, show_default=True, help="Best of this many runs per row.")
@click.option("--pyg", is_flag=True,
              help="Instead: TemporalData through torch_geometric's DataLoader, beside HiVT's .pt cache "
                   "(admbench.bench.pyg_loader; needs the [pyg] extra).")
@click.option("--workers", type=int, default=0, show_default=True, help="--pyg: DataLoader worker processes.")
@click.option("--json", "json_out", type=click.Path(path_type=Path), default=None,
              help="Also write the report as JSON here.")
def command(shards: Path, split: str, batch_size: int, threads: int, shuffle: bool, repeat: int, pyg: bool,
            workers: int, json_out: Path | None) -> None:
    """Parquet -> Batch throughput (streaming and cached) beside the raw Parquet read floor."""
    if pyg:
        from admbench.bench.pyg_loader import format_pyg_report, run_pyg_loader_bench

        report = run_pyg_loader_bench(shards, split, batch_size, workers, threads, shuffle, max(1, repeat))
        click.echo(format_pyg_report(report))
    else:
        report = run_loader_bench(shards, split, batch_size, threads, shuffle, max(1, repeat))
        click.echo(format_report(report))
    if json_out is not None:
        from admbench.shards.manifest import atomic_write_json

        atomic_write_json(json_out, report)
