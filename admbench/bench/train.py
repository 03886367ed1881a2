"""``admbench bench train``: training throughput (scenes/s) and the share of time spent loading data.

What is timed (:mod:`admbench.training.throughput`): the training step exactly as
:mod:`admbench.training.loop` runs it — fetch the next
batch from :class:`~admbench.data.reader.SceneLoader` (shuffled, the shard decode cached as in
training), move it to the device, ``losses(batch, stage)``, backward, AdamW step with HiVT's
weight-decay split — for each (model, hidden) pair in one process, after untimed warm-up steps.
``data share`` is the fraction of the timed wall clock spent waiting for the loader.  The first
row is the baseline the others are compared to (``vs first``).  Weights start untrained: a step's
cost does not depend on their values.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click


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


def step_options(command: Any) -> Any:
    """The options of a training-step timing (shards, models, sizes, steps, batch): ``bench train``'s,
    shared by the developers' floor and baseline benches."""
    for opt in reversed([
        click.option("--shards", type=click.Path(path_type=Path), required=True, help="Shard directory."),
        click.option("--split", default="train", show_default=True),
        click.option("--hidden", default="64,128", show_default=True, help="Comma-separated hidden sizes."),
        click.option("--models", default="adm", show_default=True, help="Comma-separated zoo models (e.g. adm,hivt)."),
        click.option("--stage", default=1, show_default=True, type=int),
        click.option("--steps", default=10, show_default=True, type=int, help="Timed steps per configuration."),
        click.option("--warmup", default=2, show_default=True, type=int, help="Untimed steps first."),
        click.option("--batch-size", default=32, show_default=True, type=int),
    ]):
        command = opt(command)
    return command


@click.command("train")
@step_options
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
    from admbench.training.throughput import measure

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
