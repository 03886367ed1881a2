"""``admbench bench train``: training throughput (scenes/s) and the share of time spent loading data.

What is timed: the training step exactly as :mod:`admbench.training.loop` runs it — fetch the next
batch from :class:`~admbench.data.reader.SceneLoader` (shuffled, the shard decode cached as in
training), move it to the device, ``losses(batch, stage)``, backward, AdamW step with HiVT's
weight-decay split — for each (model, hidden) pair in one process, after untimed warm-up steps.
``data share`` is the fraction of the timed wall clock spent waiting for the loader.  The first
row is the baseline the others are compared to (``vs first``).  Weights start untrained: a step's
cost does not depend on their values.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import click


def measure(shards: Path, model_name: str, hidden: int, *, stage: int = 1, steps: int = 10, warmup: int = 2,
            batch_size: int = 32, split: str = "train", device: str = "cpu", seed: int = 0,
            model_config: dict[str, Any] | None = None, bf16: bool = False, floor: bool = False) -> dict[str, Any]:
    """Time ``steps`` training steps of ``model_name`` at ``hidden`` after ``warmup`` untimed ones
    (``model_config``: further zoo config keys, e.g. the pipeline's small models; ``bf16``: the loss
    under bfloat16 autocast, as ``train --bf16`` runs it; ``floor``: also the matrix products of one
    step, forward and backward, and its random draws (dropout's masks) replayed alone
    (:mod:`admbench.bench.floor`): the step time no speed-up that keeps the outputs for the same
    seed goes below, and the scenes/s ceiling it sets)."""
    import contextlib

    import torch

    from admbench.core.device import resolve_device
    from admbench.core.memory import retain_freed_memory
    from admbench.errors import AdmbenchError
    from admbench.inference.load import shard_lengths
    from admbench.models.checkpoint import build_model_from_dict
    from admbench.training.loop import open_loader
    from admbench.training.optim import build_optimizer

    dev = torch.device(resolve_device(device))
    if floor and (dev.type != "cpu" or bf16):
        raise AdmbenchError("the floor replays float32 CPU products and draws: use --device cpu, without bf16")
    retain_freed_memory()  # as the training loop does
    torch.manual_seed(seed)
    # the model is built for the shards' time axis (20 / 30 steps on Argoverse 1, 50 / 60 on Argoverse 2)
    model = build_model_from_dict(model_name, {**shard_lengths(shards), **(model_config or {}), "hidden": hidden})
    if stage not in model.stages:
        raise AdmbenchError(f"model {model_name!r} has no stage {stage}")
    params = model.configure_stage(stage)
    model.to(dev).train()
    opt = build_optimizer(model, params, lr=5e-4, weight_decay=1e-4)
    loader = open_loader(shards, split, batch_size, shuffle=True, seed=seed, rank=0, world_size=1, drop_last=False)
    if len(loader) < 1:
        raise AdmbenchError(f"no batches in split {split!r}", shards)

    def sync() -> None:
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    def batches():  # noqa: ANN202 - endless, reshuffled per pass
        epoch = 0
        while True:
            loader.set_epoch(epoch)
            yield from loader
            epoch += 1

    it = batches()
    data_s = total_s = 0.0
    scenes = 0
    for i in range(warmup + steps):
        sync()
        t0 = time.perf_counter()
        batch = next(it).to(dev)
        sync()
        t1 = time.perf_counter()
        with torch.autocast(device_type=dev.type, dtype=torch.bfloat16) if bf16 else contextlib.nullcontext():
            loss = model.losses(batch, stage)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sync()
        t2 = time.perf_counter()
        if i >= warmup:
            data_s += t1 - t0
            total_s += t2 - t0
            scenes += batch.num_scenes
    out = {"model": model_name, "hidden": hidden, "stage": stage, "batch_size": batch_size, "steps": steps,
           "scenes": scenes, "scenes_per_s": scenes / total_s, "ms_per_step": 1000.0 * total_s / steps,
           "data_share": data_s / total_s, "parameters": sum(p.numel() for p in params)}
    if floor:
        from admbench.bench.floor import capture, summarise

        def step() -> None:
            opt.zero_grad(set_to_none=True)
            model.losses(batch, stage)["loss"].backward()

        fl = summarise(*capture(step), repeats=5)
        out["floor"] = {**fl, "scenes_per_s_ceiling": batch.num_scenes / (fl["floor_ms"] / 1e3),
                        "step_scenes": batch.num_scenes}
    return out


def side_by_side(shards: Path, baseline: Path, model_name: str, hidden: int, *, stage: int = 1, steps: int = 6,
                 warmup: int = 1, rounds: int = 3, batch_size: int = 32, split: str = "train",
                 threads: int | None = None, seed: int = 0) -> dict[str, Any]:
    """This checkout against ``baseline`` on CPU, each in its own process: the same first batches of
    the shuffled loader (decoded once, cycled), the same seeds per step, ``rounds`` interleaved blocks
    of ``steps // rounds`` steps each. Per side: median ms of forward, backward and optimiser step,
    scenes/s, and the step losses (which must agree: the same seed gives the same loss)."""
    import os

    import numpy as np

    from admbench.bench.baseline import interleaved, pair

    load = [os.getloadavg()[0]]
    workers = pair(baseline, threads)
    try:
        setup = {"shards": str(shards), "split": split, "model": model_name, "hidden": hidden, "stage": stage,
                 "batch_size": batch_size, "seed": seed, "distinct_batches": max(1, steps)}
        info = [w.call("setup_train", **setup) for w in workers]
        for w in workers:
            if warmup:
                w.call("time_train", warmup=warmup, n=0)
        per = interleaved(workers, rounds, "time_train", warmup=0, n=max(1, steps // rounds))
    finally:
        for w in workers:
            w.close()
    load.append(os.getloadavg()[0])
    out: dict[str, Any] = {"model": model_name, "hidden": hidden, "stage": stage, "batch_size": batch_size,
                           "parameters": info[0]["parameters"], "load_avg_1m": [round(x, 2) for x in load]}
    for side, blocks in zip(("now", "base"), per):
        rows = [r for b in blocks for r in b["rows"]]
        parts = {k: float(np.median([r[k] for r in rows])) for k in ("forward", "backward", "optimizer")}
        total = sum(r["forward"] + r["backward"] + r["optimizer"] for r in rows) / 1000.0
        out[side] = {**parts, "steps": len(rows), "scenes_per_s": sum(r["scenes"] for r in rows) / total,
                     "losses": [r["loss"] for r in rows]}
    out["speedup"] = out["now"]["scenes_per_s"] / out["base"]["scenes_per_s"]
    n = min(len(out["now"]["losses"]), len(out["base"]["losses"]))
    out["max_loss_diff"] = float(max(abs(a - b) for a, b in zip(out["now"]["losses"][:n], out["base"]["losses"][:n])))
    return out


def markdown(rows: list[dict[str, Any]], machine: dict[str, Any]) -> str:
    base = rows[0]["scenes_per_s"]
    lines = ["| model | hidden | stage | batch | trainable params | scenes/s | ms/step | data share | vs first |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['hidden']} | {r['stage']} | {r['batch_size']} | {r['parameters']:,} | "
                     f"{r['scenes_per_s']:.2f} | {r['ms_per_step']:.0f} | {100 * r['data_share']:.2f}% | "
                     f"{r['scenes_per_s'] / base:.2f}x |")
    for r in rows:
        if "floor" in r:
            fl = r["floor"]
            lines.append(f"\n{r['model']} hidden {r['hidden']}, one step of {fl['step_scenes']} scenes replayed alone: "
                         f"{fl['products']} matrix products ({fl['gmac']:.2f} GMAC, forward and backward) "
                         f"{fl['replay_ms']:.0f} ms, {fl['draws']} random draws ({fl['draw_elements'] / 1e6:.1f} M "
                         f"values) {fl['draw_ms']:.0f} ms; together {100 * fl['floor_ms'] / r['ms_per_step']:.0f} % "
                         f"of the measured step; ceiling {fl['scenes_per_s_ceiling']:.2f} scenes/s")
    lines.append("")
    lines.append("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items()))
    return "\n".join(lines) + "\n"


@click.command("train")
@click.option("--shards", type=click.Path(path_type=Path), required=True, help="Shard directory.")
@click.option("--split", default="train", show_default=True)
@click.option("--hidden", default="64,128", show_default=True, help="Comma-separated hidden sizes.")
@click.option("--models", default="adm", show_default=True, help="Comma-separated zoo models (e.g. adm,hivt).")
@click.option("--stage", default=1, show_default=True, type=int)
@click.option("--steps", default=10, show_default=True, type=int, help="Timed steps per configuration.")
@click.option("--warmup", default=2, show_default=True, type=int, help="Untimed steps first.")
@click.option("--batch-size", default=32, show_default=True, type=int)
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda[:N] or auto.")
@click.option("--num-threads", type=int, help="torch.set_num_threads (default: torch's).")
@click.option("--out", type=click.Path(path_type=Path), help="Also write the figures as JSON here.")
@click.option("--baseline", type=click.Path(path_type=Path, file_okay=False, exists=True), default=None,
              help="Root of another admbench checkout: time its training step side by side with this one's "
              "(CPU, interleaved rounds, same batches and seeds) and print both.")
@click.option("--rounds", default=3, show_default=True, type=int, help="Interleaved blocks with --baseline.")
@click.option("--floor", is_flag=True, help="Also replay one step's matrix products (forward and backward) and random "
              "draws alone: the floor of any speed-up that keeps the outputs for the seed, and the scenes/s "
              "ceiling it sets (CPU; not with --baseline).")
def command(shards: Path, split: str, hidden: str, models: str, stage: int, steps: int, warmup: int,
            batch_size: int, device: str, num_threads: int | None, out: Path | None, baseline: Path | None,
            rounds: int, floor: bool) -> None:
    """Training throughput in scenes/s per (model, hidden), with the data-loading share."""
    import json
    import os

    import torch

    from admbench.core.provenance import machine_description, provenance
    from admbench.errors import AdmbenchError

    if num_threads:
        torch.set_num_threads(num_threads)
    try:
        sizes = [int(h) for h in hidden.split(",") if h.strip()]
    except ValueError as exc:
        raise AdmbenchError(f"--hidden must be comma-separated integers, got {hidden!r}") from exc
    if steps < 1 or not sizes:
        raise AdmbenchError("--steps must be >= 1 and --hidden must name at least one size")
    if floor and baseline is not None:
        raise AdmbenchError("--floor runs in this process: use it without --baseline")
    if baseline is not None:
        click.echo(f"machine: {json.dumps(machine_description())}  device: cpu, threads {num_threads}; "
                   f"baseline {baseline}; {rounds} interleaved rounds, batch {batch_size}, stage {stage}")
        for m in (m.strip() for m in models.split(",") if m.strip()):
            for h in sizes:
                r = side_by_side(shards, baseline, m, h, stage=stage, steps=steps, warmup=warmup, rounds=rounds,
                                 batch_size=batch_size, split=split, threads=num_threads)
                click.echo(f"{m} hidden {h}: scenes/s base {r['base']['scenes_per_s']:.2f} now "
                           f"{r['now']['scenes_per_s']:.2f} (x{r['speedup']:.2f}); max |loss now - base| "
                           f"{r['max_loss_diff']:.2e}; load {r['load_avg_1m']}")
                for part in ("forward", "backward", "optimizer"):
                    shares = [r[side][part] / sum(r[side][p] for p in ("forward", "backward", "optimizer"))
                              for side in ("base", "now")]
                    click.echo(f"  {part:>9s} ms/step base {r['base'][part]:8.1f} ({100 * shares[0]:4.1f} %)  now "
                               f"{r['now'][part]:8.1f} ({100 * shares[1]:4.1f} %)  now/base "
                               f"{r['now'][part] / r['base'][part]:5.2f}")
        return
    rows = [measure(shards, m.strip(), h, stage=stage, steps=steps, warmup=warmup, batch_size=batch_size,
                    split=split, device=device, floor=floor)
            for m in models.split(",") if m.strip() for h in sizes]
    machine = {**machine_description(), "device": device,
               "load_avg_1m": round(os.getloadavg()[0], 2)}  # other processes sharing the cores skew figures
    click.echo(markdown(rows, machine), nl=False)
    if out is not None:
        from admbench.core.atomic import write_text_atomic

        write_text_atomic(out, json.dumps({"results": rows, "machine": machine, **provenance()}, indent=2) + "\n")
