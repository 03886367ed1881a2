"""``admbench bench samplers``: few-step samplers timed side by side on one model, calls interleaved.

The target: a 5-step DPM-Solver++(2M) forecast costs within 10% of DDIM-5's. Both make 5
denoiser calls; DPM-Solver++ adds a few tensor axpys per step, so the difference is small next to
the noise of a shared machine. To measure it fairly the samplers are called round-robin (DDIM-5,
DPM++-5, DDIM-5, ...) on the same model, scene and process, so a burst of load hits all of them
alike, and the ratio of medians is reported beside the machine and its load average. What is timed is
:func:`admbench.inference.forecast.sample` (``model.predict``: encoder included, AGENT only, K modes),
exactly as ``admbench bench inference`` and the tables time it.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import click
import numpy as np

DEFAULT_SPECS = ("ddim-5", "dpmsolver++-5", "ddim-trailing-5", "adm-5")
SAMPLERS = ("ddim", "ddim-trailing", "dpmsolver++", "adm")


def _parse(spec: str) -> tuple[str, int]:
    from admbench.errors import AdmbenchError

    name, _, steps = spec.rpartition("-")
    if name not in SAMPLERS or not steps.isdigit():
        raise AdmbenchError(f"sampler spec {spec!r} should be NAME-STEPS with NAME in {', '.join(SAMPLERS)}")
    return name, int(steps)


def run_sampler_bench(specs: tuple[str, ...] = DEFAULT_SPECS, hidden: int = 128, k: int = 6, actors: int = 33,
                      lanes: int = 450, rounds: int = 40, warmup: int = 3, shards: Path | None = None,
                      split: str = "val", device: str = "cpu", threads: int | None = None,
                      seed: int = 0) -> dict[str, object]:
    """{"machine", "load_avg", "results": {spec: {median_ms, p90_ms, min_ms, ratio_to_first}}}, every
    spec called once per round, in turn."""
    import torch

    from admbench.bench.inference import bench_setup
    from admbench.core.provenance import machine_description
    from admbench.inference.forecast import sample, sync
    from admbench.inference.options import SamplerOptions

    parsed = [(_parse(s), s) for s in specs]
    scene, batch, model, gen = bench_setup(shards, split, actors, lanes, seed, hidden, k, device, threads)
    dev = torch.device(device)

    def call(name: str, steps: int) -> float:
        opts = SamplerOptions(k=k, sampler=name, steps=None if name == "adm" else steps)
        sync(dev)
        t0 = time.perf_counter()
        with torch.inference_mode():
            sample(model, batch, batch.agent_index, opts, gen)
        sync(dev)
        return (time.perf_counter() - t0) * 1e3

    for _ in range(warmup):
        for (name, steps), _spec in parsed:
            call(name, steps)
    load_before = os.getloadavg()
    times: dict[str, list[float]] = {spec: [] for _, spec in parsed}
    for _ in range(rounds):
        for (name, steps), spec in parsed:
            times[spec].append(call(name, steps))
    first = float(np.median(times[parsed[0][1]]))
    results = {spec: {"median_ms": float(np.median(t)), "p90_ms": float(np.percentile(t, 90)),
                      "min_ms": float(np.min(t)), "ratio_to_first": float(np.median(t)) / first, "calls": len(t)}
               for spec, t in times.items()}
    return {"machine": machine_description(), "device": device, "load_avg": [load_before, os.getloadavg()],
            "scene": {"actors": scene.num_actors, "lanes": scene.num_lanes}, "hidden": hidden, "k": k,
            "results": results}


@click.command("samplers")
@click.option("--sampler", "specs", multiple=True, help=f"NAME-STEPS (repeatable); default {' '.join(DEFAULT_SPECS)}; "
              "ratios are to the first.")
@click.option("--hidden", default=128, show_default=True)
@click.option("--k", "k", default=6, show_default=True)
@click.option("--actors", default=33, show_default=True)
@click.option("--lanes", default=450, show_default=True)
@click.option("--rounds", default=40, show_default=True, help="Timed calls per sampler (interleaved).")
@click.option("--warmup", default=3, show_default=True)
@click.option("--shards", type=click.Path(path_type=Path, file_okay=False, exists=True), default=None)
@click.option("--split", default="val", show_default=True)
@click.option("--device", default="cpu", show_default=True)
@click.option("--threads", type=int, default=None)
@click.option("--json", "as_json", is_flag=True)
def command(specs: tuple[str, ...], hidden: int, k: int, actors: int, lanes: int, rounds: int, warmup: int,
            shards: Path | None, split: str, device: str, threads: int | None, as_json: bool) -> None:
    """Few-step samplers (DDIM, DDIM trailing, DPM-Solver++, ADM) timed round-robin on one model."""
    import json

    out = run_sampler_bench(specs or DEFAULT_SPECS, hidden, k, actors, lanes, rounds, warmup, shards, split, device,
                            threads)
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
    la = out["load_avg"]
    click.echo(f"machine: {json.dumps(out['machine'])}  device: {out['device']}  "
               f"load avg before/after: {la[0][0]:.2f} / {la[1][0]:.2f}")
    click.echo(f"scene: {out['scene']['actors']} actors, {out['scene']['lanes']} lanes; hidden {out['hidden']}, "
               f"K {out['k']}, AGENT only, calls interleaved")
    click.echo(f"{'sampler':>16s} {'median ms':>10s} {'p90 ms':>9s} {'min ms':>8s} {'x first':>8s} {'n':>4s}")
    for spec, r in out["results"].items():
        click.echo(f"{spec:>16s} {r['median_ms']:>10.2f} {r['p90_ms']:>9.2f} {r['min_ms']:>8.2f} "
                   f"{r['ratio_to_first']:>8.3f} {r['calls']:>4d}")
