"""The floor of exact work of a forecast and of a training step (``python -m benchmarks.floor inference|train``).

``inference`` times the samplers as ``admbench bench inference`` does, then replays each ADM part's
matrix products and random draws alone (:mod:`benchmarks.replay`) and says what they bound: ADM-5
can take no less than their sum without dropping work, and the DDPM-1000 / ADM-5 ratio can rise to
at most ``ratio_bound_*`` by a faster encoder, estimator and heads. ``train`` times training steps as
``admbench bench train`` does, then replays one step's products (forward and backward) and draws
(dropout's masks): the step time no speed-up that keeps the outputs for the same seed goes below,
and the scenes/s ceiling it sets. Both run float32 on the CPU, in this process.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import click
import torch

from admbench.bench.inference import timing_options
from admbench.bench.train import step_options
from admbench.errors import AdmbenchError
from benchmarks import Lab
from benchmarks.replay import capture, gemm_rate, summarise


def adm_floor(model: Any, batch: Any, k: int, gen: torch.Generator, results: dict[str, dict[str, float]],
              split: dict[str, float]) -> dict[str, object]:
    """The matrix products and random draws of each part of one ADM forecast replayed alone, and
    what they bound: ADM-5 can take no less than their sum without dropping work, and the
    DDPM-1000 / ADM-5 ratio can rise to at most ``ratio_bound_*`` by a faster encoder, estimator
    and heads (every part but the denoiser at its floor, the denoiser as measured: a faster denoiser
    only lowers that ratio, whose numerator holds 1000 of its calls and denominator 5). Each bound
    twice: with the products as replayed (``ratio_bound_replay``) and with their
    multiply-accumulates at the rate of one large product (``ratio_bound_rate``), which no kernel
    for these shapes exceeds; the draws as replayed in both."""
    from admbench.bench.split import adm_parts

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


def inference_floor(hidden: int = 128, k: int = 6, actors: int = 33, lanes: int = 450, repeats: int = 30,
                    warmup: int = 3, slow_repeats: int = 3, samplers: tuple[str, ...] | None = None,
                    shards: Path | None = None, split: str = "val", threads: int | None = None,
                    seed: int = 0) -> dict[str, Any]:
    """``admbench bench inference``'s figures (CPU) with :func:`adm_floor` under "floor". The floor
    is recorded on a model and batch built again from the same seed (the replay depends only on the
    shapes)."""
    from admbench.bench.inference import DEFAULT_SAMPLERS, bench_setup, run_inference_bench

    out = run_inference_bench(hidden, k, actors, lanes, repeats, warmup, slow_repeats, samplers or DEFAULT_SAMPLERS,
                              shards, split, "cpu", threads, seed)
    _, batch, model, gen = bench_setup(shards, split, actors, lanes, seed, hidden, k, "cpu", threads)
    return {**out, "floor": adm_floor(model, batch, k, gen, out["results"], out["split_ms"])}


def print_inference_floor(fl: dict, split: dict[str, float]) -> None:  # noqa: ANN001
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


def train_floor(shards: Path, model_name: str, hidden: int, *, stage: int = 1, steps: int = 10, warmup: int = 2,
                batch_size: int = 32, split: str = "train", seed: int = 0) -> dict[str, Any]:
    """``admbench bench train``'s row (CPU) with, under "floor", one step's matrix products (forward
    and backward) and random draws replayed alone, on the last timed batch, and the scenes/s ceiling."""
    from admbench.training.throughput import step_rig, time_steps

    rig = step_rig(shards, model_name, hidden, stage=stage, batch_size=batch_size, split=split, device="cpu",
                   seed=seed)
    row, batch = time_steps(rig, steps, warmup)

    def step() -> None:
        rig.opt.zero_grad(set_to_none=True)
        rig.model.losses(batch, stage)["loss"].backward()

    fl = summarise(*capture(step), repeats=5)
    return {**row, "floor": {**fl, "scenes_per_s_ceiling": batch.num_scenes / (fl["floor_ms"] / 1e3),
                             "step_scenes": batch.num_scenes}}


def train_floor_lines(rows: list[dict[str, Any]]) -> list[str]:
    """One line per row: the step's products and draws, their share of the measured step, the ceiling."""
    lines = []
    for r in rows:
        fl = r["floor"]
        lines.append(f"{r['model']} hidden {r['hidden']}, one step of {fl['step_scenes']} scenes replayed alone: "
                     f"{fl['products']} matrix products ({fl['gmac']:.2f} GMAC, forward and backward) "
                     f"{fl['replay_ms']:.0f} ms, {fl['draws']} random draws ({fl['draw_elements'] / 1e6:.1f} M "
                     f"values) {fl['draw_ms']:.0f} ms; together {100 * fl['floor_ms'] / r['ms_per_step']:.0f} % "
                     f"of the measured step; ceiling {fl['scenes_per_s_ceiling']:.2f} scenes/s")
    return lines


@click.group(cls=Lab, context_settings={"help_option_names": ["-h", "--help"]})
def cli() -> None:
    """The floor of exact work: matrix products and random draws replayed alone (CPU, float32)."""


@cli.command("inference")
@timing_options
@click.option("--shards", type=click.Path(path_type=Path, file_okay=False, exists=True), default=None,
              help="Use a real scene from this shard directory instead of a synthetic one.")
@click.option("--split", default="val", show_default=True, help="Split of --shards to take the scene from.")
@click.option("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def inference(hidden: int, k: int, actors: int, lanes: int, repeats: int, warmup: int, slow_repeats: int,
              samplers: tuple[str, ...], shards: Path | None, split: str, threads: int | None, as_json: bool) -> None:
    """The samplers' latency as bench inference times it, then each ADM part's floor and the ratio it allows."""
    from admbench.bench.inference import print_report

    out = inference_floor(hidden, k, actors, lanes, repeats, warmup, slow_repeats, samplers or None, shards, split,
                          threads)
    if as_json:
        click.echo(json.dumps(out, indent=2))
        return
    print_report(out)
    print_inference_floor(out["floor"], out["split_ms"])


@cli.command("train")
@step_options
@click.option("--num-threads", type=int, help="torch.set_num_threads (default: torch's).")
@click.option("--out", type=click.Path(path_type=Path), help="Also write the figures as JSON here.")
def train(shards: Path, split: str, hidden: str, models: str, stage: int, steps: int, warmup: int,
          batch_size: int, num_threads: int | None, out: Path | None) -> None:
    """Training throughput as bench train measures it, then one step's floor and the scenes/s ceiling."""
    from admbench.bench.train import markdown
    from admbench.core.provenance import machine_description, provenance

    if num_threads:
        torch.set_num_threads(num_threads)
    try:
        sizes = [int(h) for h in hidden.split(",") if h.strip()]
    except ValueError as exc:
        raise AdmbenchError(f"--hidden must be comma-separated integers, got {hidden!r}") from exc
    if steps < 1 or not sizes:
        raise AdmbenchError("--steps must be >= 1 and --hidden must name at least one size")
    rows = [train_floor(shards, m.strip(), h, stage=stage, steps=steps, warmup=warmup, batch_size=batch_size,
                        split=split)
            for m in models.split(",") if m.strip() for h in sizes]
    machine = {**machine_description(), "device": "cpu", "load_avg_1m": round(os.getloadavg()[0], 2)}
    click.echo(markdown(rows, machine), nl=False)
    click.echo("\n".join(train_floor_lines(rows)))
    if out is not None:
        from admbench.core.atomic import write_text_atomic

        write_text_atomic(out, json.dumps({"results": rows, "machine": machine, **provenance()}, indent=2) + "\n")


if __name__ == "__main__":
    cli(prog_name="python -m benchmarks.floor")
