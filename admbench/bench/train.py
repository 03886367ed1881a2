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
            model_config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Time ``steps`` training steps of ``model_name`` at ``hidden`` after ``warmup`` untimed ones
    (``model_config``: further zoo config keys, e.g. the pipeline's small models)."""
    import torch

    from admbench.core.device import resolve_device
    from admbench.errors import AdmbenchError
    from admbench.models.checkpoint import build_model_from_dict
    from admbench.training.loop import open_loader
    from admbench.training.optim import build_optimizer

    dev = torch.device(resolve_device(device))
    torch.manual_seed(seed)
    model = build_model_from_dict(model_name, {**(model_config or {}), "hidden": hidden})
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
    return {"model": model_name, "hidden": hidden, "stage": stage, "batch_size": batch_size, "steps": steps,
            "scenes": scenes, "scenes_per_s": scenes / total_s, "ms_per_step": 1000.0 * total_s / steps,
            "data_share": data_s / total_s, "parameters": sum(p.numel() for p in params)}


def markdown(rows: list[dict[str, Any]], machine: dict[str, Any]) -> str:
    base = rows[0]["scenes_per_s"]
    lines = ["| model | hidden | stage | batch | trainable params | scenes/s | ms/step | data share | vs first |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['hidden']} | {r['stage']} | {r['batch_size']} | {r['parameters']:,} | "
                     f"{r['scenes_per_s']:.2f} | {r['ms_per_step']:.0f} | {100 * r['data_share']:.2f}% | "
                     f"{r['scenes_per_s'] / base:.2f}x |")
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
def command(shards: Path, split: str, hidden: str, models: str, stage: int, steps: int, warmup: int,
            batch_size: int, device: str, num_threads: int | None, out: Path | None) -> None:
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
    rows = [measure(shards, m.strip(), h, stage=stage, steps=steps, warmup=warmup, batch_size=batch_size,
                    split=split, device=device)
            for m in models.split(",") if m.strip() for h in sizes]
    machine = {**machine_description(), "device": device,
               "load_avg_1m": round(os.getloadavg()[0], 2)}  # other processes sharing the cores skew figures
    click.echo(markdown(rows, machine), nl=False)
    if out is not None:
        from admbench.core.atomic import write_text_atomic

        write_text_atomic(out, json.dumps({"results": rows, "machine": machine, **provenance()}, indent=2) + "\n")
