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
                        threads: int | None = None, seed: int = 0, floor: bool = False) -> dict[str, object]:
    """Time each sampler; returns {"machine", "scene", "results": {name: {median_ms, p90_ms, min_ms,
    steps, repeats}}}. The minimum is printed too: on a shared machine it is the figure least
    disturbed by other processes. ``floor``: also :func:`adm_floor` under "floor"."""
    import torch

    from admbench.bench.timing_worker import component_split
    from admbench.core.provenance import machine_description
    from admbench.errors import AdmbenchError
    from admbench.inference.forecast import sample
    from admbench.inference.options import SamplerOptions
    from admbench.inference.timing import time_calls

    scene, batch, model, gen = bench_setup(shards, split, actors, lanes, seed, hidden, k, device, threads)
    results: dict[str, dict[str, float]] = {}
    for spec in samplers:
        name, steps = _spec(spec)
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

    extra = {"floor": adm_floor(model, batch, k, gen, results, split)} if floor else {}

    return {"machine": machine_description(), "device": device, "split_ms": split,
            "load_avg_1m": round(os.getloadavg()[0], 2),
            "scene": {"seq_id": int(scene.seq_id), "scenario_id": scene.scenario_id, "dataset": scene.dataset,
                      "actors": scene.num_actors, "lanes": scene.num_lanes,
                      "lane_actor_pairs": int(scene.lane_actor_index.shape[1]),
                      "source": "synthetic" if shards is None else str(scene.source)},
            "hidden": hidden, "k": k, "results": results, **extra}


def adm_floor(model, batch, k: int, gen, results: dict[str, dict[str, float]],  # noqa: ANN001 - model, Batch, Generator
              split: dict[str, float]) -> dict[str, object]:
    """The matrix products and random draws of each part of one ADM forecast replayed alone
    (:mod:`admbench.bench.floor`), and what they bound: ADM-5 can take no less than their sum
    without dropping work, and the DDPM-1000 / ADM-5 ratio can rise to at most ``ratio_bound_*``
    by a faster encoder, estimator and heads (every part but the denoiser at its floor, the
    denoiser as measured: a faster denoiser only lowers that ratio, whose numerator holds 1000 of
    its calls and denominator 5). Each bound twice:
    with the products as replayed (``ratio_bound_replay``) and with their multiply-accumulates at
    the rate of one large product (``ratio_bound_rate``), which no kernel for these shapes exceeds;
    the draws as replayed in both."""
    import torch

    from admbench.bench.floor import capture, gemm_rate, summarise
    from admbench.bench.timing_worker import adm_parts

    parts = adm_parts(model, batch, k, gen)
    with torch.inference_mode():
        for _, call in parts:  # warm, in order: each part reads what the one before left
            call()
        recorded = {name: capture(call) for name, call in parts}
    by_part = {name: summarise(*rec) for name, rec in recorded.items()}
    out: dict[str, object] = {"parts": by_part, "adm_floor_ms": sum(v["floor_ms"] for v in by_part.values()),
                              "gemm_rate_gmac_s": gemm_rate()}
    if "ddpm-1000" in results and "adm-5" in results and split:
        ddpm, adm = results["ddpm-1000"]["median_ms"], results["adm-5"]["median_ms"]
        out["ratio_now"] = ddpm / adm
        floors = {"replay": {name: v["floor_ms"] for name, v in by_part.items()},
                  "rate": {name: 1e3 * v["gmac"] / out["gemm_rate_gmac_s"] + v["draw_ms"]
                           for name, v in by_part.items()}}
        for kind, floor_ms in floors.items():
            cut = {name: max(split[name] - floor_ms[name], 0.0) for name in ("encoder", "estimator", "heads")}
            shared = cut["encoder"] + cut["heads"]  # DDPM runs the encoder and heads too, not the estimator
            # the forecast can go no lower than those floors and the denoiser's measured steps, even
            # when its own median and the separately timed split disagree by more than the cuts
            least = sum(floor_ms[name] for name in cut) + split["denoiser steps"]
            out[f"ratio_bound_{kind}"] = (ddpm - shared) / max(adm - shared - cut["estimator"], least)
    return out


def _spec(spec: str) -> tuple[str, int]:
    name, _, steps_s = spec.partition("-")
    if name not in ("ddpm", "ddim", "adm") or not steps_s.isdigit():
        from admbench.errors import AdmbenchError

        raise AdmbenchError(f"sampler spec {spec!r} should look like ddpm-1000, ddim-50 or adm-5")
    return name, int(steps_s)


def run_side_by_side(baseline: Path, hidden: int = 128, k: int = 6, actors: int = 33, lanes: int = 450,
                     repeats: int = 30, warmup: int = 3, slow_repeats: int = 3, rounds: int = 6,
                     samplers: tuple[str, ...] = DEFAULT_SAMPLERS, threads: int | None = None,
                     seed: int = 0) -> dict[str, object]:
    """This checkout against ``baseline`` (another checkout's root), each in its own process,
    synthetic scene, CPU: every sampler's calls are split into ``rounds`` blocks that alternate
    between the two (which goes first alternates too), so both see the same load; the component
    split is taken ``rounds`` times each way. Returns medians per side and their ratios."""
    import os

    from admbench.bench.baseline import interleaved, pair
    from admbench.core.provenance import machine_description

    load = [os.getloadavg()[0]]
    workers = pair(baseline, threads)
    try:
        setup = {"hidden": hidden, "k": k, "actors": actors, "lanes": lanes, "seed": seed}
        for w in workers:
            w.call("setup_inference", **setup)
        results: dict[str, dict[str, float]] = {}
        for spec in samplers:
            name, steps = _spec(spec)
            slow = steps > 100
            r = min(rounds, slow_repeats) if slow else rounds  # a slow sampler: one call per round
            n = 1 if slow else max(1, repeats // rounds)
            per = interleaved(workers, r, "time_inference", sampler=name, steps=steps,
                              warmup=0 if slow else warmup, n=n)
            row: dict[str, float] = {"steps": steps, "repeats": n * r}
            for side, blocks in zip(("now", "base"), per):
                wall = np.concatenate([b["wall"] for b in blocks])
                cpu = np.concatenate([b["cpu"] for b in blocks])
                row[f"{side}_median_ms"] = float(np.median(wall))
                row[f"{side}_min_ms"] = float(wall.min())
                row[f"{side}_cpu_ms"] = float(np.median(cpu))
            row["ratio"] = row["now_median_ms"] / row["base_median_ms"]
            results[spec] = row
            load.append(os.getloadavg()[0])
        splits = interleaved(workers, rounds, "split_inference", warmup=1)
        split = {part: {"now": float(np.median([s[part] for s in splits[0]])),
                        "base": float(np.median([s[part] for s in splits[1]]))} for part in splits[0][0]}
    finally:
        for w in workers:
            w.close()
    load.append(os.getloadavg()[0])
    return {"machine": machine_description(), "device": "cpu", "baseline": str(baseline), "hidden": hidden,
            "k": k, "actors": actors, "lanes": lanes, "threads": threads, "rounds": rounds, "results": results,
            "split_ms": split, "load_avg_1m": [round(x, 2) for x in load]}


def _print_side_by_side(out: dict) -> None:  # noqa: ANN001
    import json

    click.echo(f"machine: {json.dumps(out['machine'])}  device: cpu, threads {out['threads']}")
    click.echo(f"synthetic scene, {out['actors']} actors, {out['lanes']} lane segments; hidden {out['hidden']}, "
               f"K {out['k']}, AGENT only; baseline {out['baseline']}; {out['rounds']} interleaved rounds")
    res = out["results"]
    now_adm = res.get("adm-5", {}).get("now_median_ms")
    base_adm = res.get("adm-5", {}).get("base_median_ms")
    click.echo(f"{'sampler':>10s} {'base ms':>9s} {'now ms':>9s} {'now/base':>9s} {'base CPU':>9s} {'now CPU':>9s} "
               f"{'base xADM':>9s} {'now xADM':>9s} {'n':>4s}")
    for spec, r in res.items():
        bx = f"{r['base_median_ms'] / base_adm:9.1f}" if base_adm else f"{'-':>9s}"
        nx = f"{r['now_median_ms'] / now_adm:9.1f}" if now_adm else f"{'-':>9s}"
        click.echo(f"{spec:>10s} {r['base_median_ms']:>9.1f} {r['now_median_ms']:>9.1f} {r['ratio']:>9.2f} "
                   f"{r['base_cpu_ms']:>9.1f} {r['now_cpu_ms']:>9.1f} {bx} {nx} {r['repeats']:>4d}")
    click.echo("ADM-5 split (median wall ms over the rounds):")
    for part, v in out["split_ms"].items():
        click.echo(f"  {part:>15s} base {v['base']:8.1f}  now {v['now']:8.1f}  now/base {v['now'] / v['base']:5.2f}")
    click.echo(f"load average (1 min) during the run: {out['load_avg_1m']}")


def _print_floor(fl: dict, split: dict[str, float]) -> None:  # noqa: ANN001
    click.echo(f"matrix products and random draws of one ADM forecast replayed alone (machine's own rate, one "
               f"2048^3 product: {fl['gemm_rate_gmac_s']:.1f} GMAC/s):")
    click.echo(f"  {'part':>15s} {'measured ms':>12s} {'products':>9s} {'GMAC':>7s} {'replay ms':>10s} {'draws':>6s} "
               f"{'draw ms':>8s} {'share':>6s}")
    for part, v in fl["parts"].items():
        ms = split.get(part, float("nan"))
        click.echo(f"  {part:>15s} {ms:12.1f} {v['products']:9d} {v['gmac']:7.3f} {v['replay_ms']:10.1f} "
                   f"{v['draws']:6d} {v['draw_ms']:8.2f} {100 * v['floor_ms'] / ms:5.0f}%")
    gmac = sum(v["gmac"] for v in fl["parts"].values())
    click.echo(f"  ADM-5 floor: {fl['adm_floor_ms']:.1f} ms ({gmac:.3f} GMAC of products: "
               f"{1e3 * gmac / fl['gemm_rate_gmac_s']:.1f} ms at the machine's own rate)")
    if "ratio_now" in fl:
        click.echo(f"  DDPM-1000 / ADM-5: {fl['ratio_now']:.1f}x now; with the encoder, estimator and heads at their "
                   f"floor at most {fl['ratio_bound_replay']:.1f}x (replayed), "
                   f"{fl['ratio_bound_rate']:.1f}x (products at the machine's own rate)")


@click.command("inference")
@click.option("--hidden", default=128, show_default=True, help="Encoder/denoiser width.")
@click.option("--k", "k", default=6, show_default=True, help="Modes per actor.")
@click.option("--actors", default=33, show_default=True, help="Actors of the synthetic scene (median Argoverse).")
@click.option("--lanes", default=450, show_default=True, help="Lane segments of the synthetic scene.")
@click.option("--repeats", default=30, show_default=True, help="Timed calls per fast sampler.")
@click.option("--warmup", default=3, show_default=True, help="Untimed calls before timing.")
@click.option("--slow-repeats", default=3, show_default=True, help="Timed calls for samplers over 100 steps.")
@click.option("--sampler", "samplers", multiple=True, help="Sampler spec (repeatable), e.g. ddim-30; "
              f"default {' '.join(DEFAULT_SAMPLERS)}.")
@click.option("--shards", type=click.Path(path_type=Path, file_okay=False, exists=True), default=None,
              help="Use a real scene from this shard directory instead of a synthetic one.")
@click.option("--split", default="val", show_default=True, help="Split of --shards to take the scene from.")
@click.option("--device", default="cpu", show_default=True, help="torch device.")
@click.option("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's).")
@click.option("--baseline", type=click.Path(path_type=Path, file_okay=False, exists=True), default=None,
              help="Root of another admbench checkout: time it side by side with this one (synthetic scene, "
              "CPU, interleaved rounds) and print both with their ratio.")
@click.option("--rounds", default=6, show_default=True, help="Interleaved blocks per sampler with --baseline.")
@click.option("--floor", is_flag=True, help="Also replay each ADM part's matrix products and random draws alone: the floor "
              "of any exact speed-up, and the DDPM-1000 / ADM-5 ratio it allows (CPU; not with --baseline).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def command(hidden: int, k: int, actors: int, lanes: int, repeats: int, warmup: int, slow_repeats: int,
            samplers: tuple[str, ...], shards: Path | None, split: str, device: str, threads: int | None,
            baseline: Path | None, rounds: int, floor: bool, as_json: bool) -> None:
    """ADM inference latency (AGENT, K modes, encoder included) beside DDPM/DDIM on the same model."""
    import json

    if floor and (baseline is not None or device != "cpu"):
        from admbench.errors import AdmbenchError

        raise AdmbenchError("--floor replays CPU matrix products in this process: use it without --baseline, "
                            "on --device cpu")
    if baseline is not None:
        out = run_side_by_side(baseline, hidden, k, actors, lanes, repeats, warmup, slow_repeats, rounds,
                               samplers or DEFAULT_SAMPLERS, threads)
        if as_json:
            click.echo(json.dumps(out, indent=2))
        else:
            _print_side_by_side(out)
        return
    out = run_inference_bench(hidden, k, actors, lanes, repeats, warmup, slow_repeats, samplers or DEFAULT_SAMPLERS,
                              shards, split, device, threads, floor=floor)
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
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
    if "floor" in out:
        _print_floor(out["floor"], out["split_ms"])
    click.echo(f"load average (1 min) at the end: {out['load_avg_1m']}")
