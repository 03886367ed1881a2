"""``admbench bench inference``: end-to-end forecast latency of one scene's AGENT, K = 6.

What is timed (adm-paper.md reading 14): ``model.predict`` on a collated one-scene batch, encoder
included, for the AGENT only, under ``torch.inference_mode`` — the same call evaluation makes.
Collating the scene is not timed. Samplers DDPM-1000, DDIM-50/20/5 and ADM-5 run on the same
model instance in the same process (untrained weights: latency does not depend on their values),
and each is reported as median / p90 ms after warm-up and as a ratio to ADM. The scene is a
synthetic one of median Argoverse size (33 actors, ~450 lane segments) unless ``--shards`` points
at a converted shard directory, in which case the scene whose actor count is closest to
``--actors`` in the first shard of ``--split`` is used.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
import numpy as np

DEFAULT_SAMPLERS = ("ddpm-1000", "ddim-50", "ddim-20", "ddim-5", "adm-5")


def _scene(shards: Path | None, split: str, actors: int, lanes: int, seed: int):  # noqa: ANN202 - Scene
    if shards is None:
        from admbench.models.random_scene import random_scene

        return random_scene(np.random.default_rng(seed), num_actors=actors, num_lanes=lanes, extent=60.0)
    from admbench.errors import AdmbenchError
    from admbench.shards.shardset import ShardSet

    shardset = ShardSet.open(shards)
    info = shardset.split(split)
    if not info.shards:
        raise AdmbenchError(f"split {split!r} holds no scenes", shards)
    scenes = shardset.read_scenes(info.shards[0])
    return min(scenes, key=lambda s: abs(s.num_actors - actors))


def bench_setup(shards: Path | None, split: str, actors: int, lanes: int, seed: int, hidden: int, k: int,
                device: str, threads: int | None):  # noqa: ANN201 - (Scene, Batch, model, Generator)
    """What every latency bench times on: one scene (random, or the one of ``shards`` nearest to
    ``actors`` actors) as a batch of one, an untrained ADM of width ``hidden`` built for that scene's
    time axis (20 / 30 steps on Argoverse 1, 50 / 60 on Argoverse 2) and a seeded generator."""
    import torch

    from admbench.data.batch import collate
    from admbench.models.zoo import build_model

    if threads is not None:
        torch.set_num_threads(threads)
    torch.manual_seed(seed)
    scene = _scene(shards, split, actors, lanes, seed)
    batch = collate([scene]).to(device)
    spec = scene.spec
    model = build_model("adm", {"hidden": hidden, "num_modes": k, "num_history": spec.num_history,
                                "num_future": spec.num_future}).to(device).eval()
    gen = torch.Generator(device=device).manual_seed(seed)
    return scene, batch, model, gen


def run_inference_bench(hidden: int = 128, k: int = 6, actors: int = 33, lanes: int = 450, repeats: int = 30,
                        warmup: int = 3, slow_repeats: int = 3, samplers: tuple[str, ...] = DEFAULT_SAMPLERS,
                        shards: Path | None = None, split: str = "val", device: str = "cpu",
                        threads: int | None = None, seed: int = 0) -> dict[str, object]:
    """Time each sampler; returns {"machine", "scene", "results": {name: {median_ms, p90_ms, min_ms,
    steps, repeats}}}. The minimum is printed too: on a shared machine it is the figure least
    disturbed by other processes."""
    import torch

    from admbench.bench.split import component_split
    from admbench.core.provenance import machine_description
    from admbench.errors import AdmbenchError
    from admbench.inference.forecast import sample
    from admbench.inference.options import SamplerOptions
    from admbench.inference.timing import time_calls

    scene, batch, model, gen = bench_setup(shards, split, actors, lanes, seed, hidden, k, device, threads)
    results: dict[str, dict[str, float]] = {}
    for spec in samplers:
        name, steps = parse_spec(spec)
        if name == "ddpm" and steps != model.config.diffusion_steps:
            raise AdmbenchError(f"ddpm runs all {model.config.diffusion_steps} steps, not {steps}")
        if name == "adm" and steps != model.config.gamma:
            raise AdmbenchError(f"adm runs gamma = {model.config.gamma} steps, not {steps}")

        sampling = SamplerOptions(k=k, sampler=name, steps=steps if name == "ddim" else None)

        def call(_i: int, sampling: SamplerOptions = sampling) -> None:
            with torch.inference_mode():
                sample(model, batch, None, sampling, gen)

        slow = steps > 100
        ms = time_calls(call, slow_repeats if slow else repeats, torch.device(device), warmup=1 if slow else warmup)
        results[spec] = {"median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
                         "min_ms": float(ms.min()),
                         "steps": steps, "repeats": int(ms.size)}
    split = component_split(model, batch, k, gen, warmup) if any(s.startswith("adm-") for s in samplers) else {}
    import os

    return {"machine": machine_description(), "device": device, "split_ms": split,
            "load_avg_1m": round(os.getloadavg()[0], 2),
            "scene": {"seq_id": int(scene.seq_id), "scenario_id": scene.scenario_id, "dataset": scene.dataset,
                      "actors": scene.num_actors, "lanes": scene.num_lanes,
                      "lane_actor_pairs": int(scene.lane_actor_index.shape[1]),
                      "source": "synthetic" if shards is None else str(scene.source)},
            "hidden": hidden, "k": k, "results": results}


def parse_spec(spec: str) -> tuple[str, int]:
    name, _, steps_s = spec.partition("-")
    if name not in ("ddpm", "ddim", "adm") or not steps_s.isdigit():
        from admbench.errors import AdmbenchError

        raise AdmbenchError(f"sampler spec {spec!r} should look like ddpm-1000, ddim-50 or adm-5")
    return name, int(steps_s)


def print_report(out: dict) -> None:  # noqa: ANN001 - the dict run_inference_bench returns
    """The sampler table, the ADM split and the load, as ``bench inference`` prints them."""
    import json

    m = out["machine"]
    click.echo(f"machine: {json.dumps(m)}  device: {out['device']}")
    sc = out["scene"]
    which = f"scenario {sc['scenario_id']}" if sc.get("scenario_id") else f"seq {sc['seq_id']}"
    click.echo(f"scene: {sc['source']} ({sc['dataset']}) {which}, {sc['actors']} actors, {sc['lanes']} lane segments, "
               f"{sc['lane_actor_pairs']} lane-actor pairs; hidden {out['hidden']}, K {out['k']}, AGENT only")
    res = out["results"]
    base = res.get("adm-5", {}).get("median_ms")
    click.echo(f"{'sampler':>10s} {'steps':>6s} {'median ms':>10s} {'p90 ms':>9s} {'min ms':>8s} {'x ADM':>8s} "
               f"{'n':>4s}")
    for spec, r in res.items():
        ratio = f"{r['median_ms'] / base:8.2f}" if base else f"{'-':>8s}"
        click.echo(f"{spec:>10s} {r['steps']:>6d} {r['median_ms']:>10.1f} {r['p90_ms']:>9.1f} {r['min_ms']:>8.1f} "
                   f"{ratio} {r['repeats']:>4d}")
    for part, ms in out["split_ms"].items():
        click.echo(f"  ADM split: {part:>15s} {ms:8.1f} ms")
    click.echo(f"load average (1 min) at the end: {out['load_avg_1m']}")


def timing_options(command: Any) -> Any:
    """The options of a latency run on one scene (model width, modes, the scene, repeats, samplers):
    ``bench inference``'s, shared by the developers' floor and baseline benches."""
    for opt in reversed([
        click.option("--hidden", default=128, show_default=True, help="Encoder/denoiser width."),
        click.option("--k", "k", default=6, show_default=True, help="Modes per actor."),
        click.option("--actors", default=33, show_default=True, help="Actors of the synthetic scene (median Argoverse)."),
        click.option("--lanes", default=450, show_default=True, help="Lane segments of the synthetic scene."),
        click.option("--repeats", default=30, show_default=True, help="Timed calls per fast sampler."),
        click.option("--warmup", default=3, show_default=True, help="Untimed calls before timing."),
        click.option("--slow-repeats", default=3, show_default=True, help="Timed calls for samplers over 100 steps."),
        click.option("--sampler", "samplers", multiple=True, help="Sampler spec (repeatable), e.g. ddim-30; "
                     f"default {' '.join(DEFAULT_SAMPLERS)}."),
    ]):
        command = opt(command)
    return command


@click.command("inference")
@timing_options
@click.option("--shards", type=click.Path(path_type=Path, file_okay=False, exists=True), default=None,
              help="Use a real scene from this shard directory instead of a synthetic one.")
@click.option("--split", default="val", show_default=True, help="Split of --shards to take the scene from.")
@click.option("--device", default="cpu", show_default=True, help="torch device.")
@click.option("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def command(hidden: int, k: int, actors: int, lanes: int, repeats: int, warmup: int, slow_repeats: int,
            samplers: tuple[str, ...], shards: Path | None, split: str, device: str, threads: int | None,
            as_json: bool) -> None:
    """ADM inference latency (AGENT, K modes, encoder included) beside DDPM/DDIM on the same model."""
    import json

    out = run_inference_bench(hidden, k, actors, lanes, repeats, warmup, slow_repeats, samplers or DEFAULT_SAMPLERS,
                              shards, split, device, threads)
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
    print_report(out)
