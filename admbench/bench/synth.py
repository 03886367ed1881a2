"""``admbench bench synth``: scenes per second of ``admbench synth``, beside a per-row baseline.

What is timed: ``write_synthetic_root`` end to end (simulation, CSV text, file writes, the map
files and the final rename) into a fresh temporary directory, ``--repeat`` times after one
untimed warm-up that builds the per-city road networks and route libraries (a one-off per process,
reported separately). Figures are wall-clock scenes/s and scenes per CPU-second (this process
plus its workers), because the CPU figure is the one that survives a busy shared machine; the
load average is printed beside them.

Baseline, measured in the same run on the same simulated batch: writing the CSV text the
straightforward way, one Python f-string per row with ``repr`` floats, against the batched polars
writer the synth uses.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import tempfile
import time
from pathlib import Path

import click
import numpy as np


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _python_rows(batch, steps: int) -> list[str]:  # noqa: ANN001 - SceneBatch
    """The baseline: the same files' text, formatted row by row in Python."""
    names = ("AV", "AGENT", "OTHERS")
    texts = []
    for b in range(batch.num_scenes):
        actors = np.flatnonzero(batch.scene == b)
        actors = actors[np.argsort(batch.slot[actors])]
        lines = ["TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n"]
        for t in range(steps):
            stamp = float(batch.timestamps[b, t])
            for a in actors:
                if batch.valid[a, t]:
                    x, y = batch.positions[a, t]
                    tid = f"00000000-0000-0000-0000-{int(batch.track_num[a]):012d}"
                    lines.append(f"{stamp!r},{tid},{names[batch.kind[a]]},{float(x)!r},{float(y)!r},{batch.city}\n")
        texts.append("".join(lines))
    return texts


def run_synth_bench(scenes: int = 2000, repeat: int = 3, seed: int = 0, workers: int = 1,
                    baseline_scenes: int = 256, measure: bool = True) -> dict:
    """Time ``write_synthetic_root`` and the CSV baseline; returns figures + machine.

    With ``measure``, the val split of the first run is read back (CSV reader + map reader) for
    the AGENT's constant-velocity FDE and the share of AGENT futures that pass a fork.
    """
    from admbench.core.provenance import machine_description
    from admbench.datasets.synth import write_synthetic_root
    from admbench.datasets.synth.csvfiles import batch_csv_texts
    from admbench.datasets.synth.routes import route_library
    from admbench.datasets.synth.traffic import simulate_batch

    t0 = time.perf_counter()
    libs = [route_library(c) for c in ("PIT", "MIA")]
    setup_s = time.perf_counter() - t0
    work = Path(tempfile.mkdtemp(prefix="admbench-bench-synth-"))
    try:
        write_synthetic_root(work / "warmup", min(scenes, 64), seed, workers=1)
        walls, cpus = [], []
        world = None
        for i in range(repeat):
            w0, c0 = time.perf_counter(), _cpu_seconds()
            write_synthetic_root(work / f"run{i}", scenes, seed, workers=workers)
            walls.append(time.perf_counter() - w0)
            cpus.append(_cpu_seconds() - c0)
            if i == 0 and measure:
                from admbench.datasets.synth.stats import measure_root

                world = measure_root(work / "run0", "val")
            shutil.rmtree(work / f"run{i}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    batch = simulate_batch(libs[0], np.random.default_rng(seed), baseline_scenes)
    t0 = time.perf_counter()
    fast = batch_csv_texts(batch)
    fast_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    slow = _python_rows(batch, 50)
    slow_s = time.perf_counter() - t0
    same = all(bytes(f) == s.encode()[len("TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n"):] for f, s in zip(fast, slow))
    best = int(np.argmin(walls))
    return {
        "scenes": scenes,
        "workers": workers,
        "repeat": repeat,
        "setup_seconds": round(setup_s, 3),
        "wall_seconds": [round(w, 3) for w in walls],
        "scenes_per_s_best": round(scenes / walls[best], 1),
        "scenes_per_s_median": round(scenes / float(np.median(walls)), 1),
        "scenes_per_cpu_s_median": round(scenes / float(np.median(cpus)), 1),
        "csv_text_scenes_per_s": {"polars_batched": round(baseline_scenes / fast_s, 1),
                                  "python_per_row_baseline": round(baseline_scenes / slow_s, 1)},
        "baseline_text_identical": same,
        "world_val": world,
        "load_average_1m": round(os.getloadavg()[0], 2),
        "machine": machine_description(),
    }


@click.command()
@click.option("--scenes", default=2000, show_default=True, type=click.IntRange(min=1))
@click.option("--repeat", default=3, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1))
@click.option("--measure/--no-measure", default=True, show_default=True,
              help="Read the val split back: AGENT constant-velocity FDE and fork share.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def command(scenes: int, repeat: int, seed: int, workers: int, measure: bool, as_json: bool) -> None:
    """Scenes/s of admbench synth (end to end) beside a per-row CSV baseline, with the machine."""
    r = run_synth_bench(scenes, repeat, seed, workers, measure=measure)
    if as_json:
        click.echo(json.dumps(r))
        return
    m = r["machine"]
    click.echo(f"machine: {m['cpu']}, {m['cores']} cores, torch threads {m['torch_threads']}, "
               f"python {m['python']}; load average {r['load_average_1m']}")
    click.echo(f"admbench synth --scenes {scenes} (workers {workers}): best {r['scenes_per_s_best']} scenes/s, "
               f"median {r['scenes_per_s_median']} scenes/s, {r['scenes_per_cpu_s_median']} scenes per CPU-second "
               f"(walls {r['wall_seconds']} s; one-off network + routes {r['setup_seconds']} s)")
    c = r["csv_text_scenes_per_s"]
    click.echo(f"CSV text only: polars batched {c['polars_batched']} scenes/s vs per-row Python baseline "
               f"{c['python_per_row_baseline']} scenes/s (x{c['polars_batched'] / c['python_per_row_baseline']:.1f}; "
               f"identical text: {r['baseline_text_identical']})")
    w = r["world_val"]
    if w:
        click.echo(f"val split read back ({w['scenes']} scenes): AGENT constant-velocity FDE (K=1 minFDE) "
                   f"mean {w['cv_fde_mean']:.2f} m, median {w['cv_fde_median']:.2f} m, p90 {w['cv_fde_p90']:.2f} m; "
                   f"AGENT futures through a junction with >= 2 exits: {100 * w['fork_share']:.1f}%")
