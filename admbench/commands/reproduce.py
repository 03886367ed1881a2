"""``admbench reproduce``: the reference results on real Argoverse 1 scenes (logic in admbench.pipeline)."""

from __future__ import annotations

from pathlib import Path

import click

from admbench.core.seeds import DEFAULT_SEED


@click.command()
@click.option("--root", required=True, type=click.Path(path_type=Path, exists=True),
              help="Argoverse 1 root: train/val/test_obs archives or folders, and map_files/.")
@click.option("--maps", type=click.Path(path_type=Path), help="map_files directory (default: ROOT/map_files).")
@click.option("--profile", "profile_name", type=click.Choice(["real-mini", "paper"]), default="real-mini",
              show_default=True,
              help="real-mini: small models, pinned epochs, about 1.5-2 h on a 2-core CPU (reports/real-mini). "
                   "paper: the paper's models (HiVT-128 encoder), 64 epochs, batch 32, lr 5e-4, the whole val split (docs/scale.md).")
@click.option("--out", type=click.Path(path_type=Path, file_okay=False),
              help="report.md and the tables (Markdown, CSV, plots): what may be committed "
                   "(default: reports/<profile>).")
@click.option("--work", type=click.Path(path_type=Path, file_okay=False),
              help="Shards, checkpoints, full tables, submission, renders (default: work/<name of --out>).")
@click.option("--budget-minutes", type=float,
              help="Fit the epochs to this wall-clock target on this machine (default: the pinned epochs of "
                   "the real-mini profile, the same on every machine; about 1.5-2 h on a 2-core CPU).")
@click.option("--seed", type=int, help=f"Training and evaluation seed (default {DEFAULT_SEED}, the committed run's).")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda[:N] or auto.")
@click.option("--num-threads", type=int, help="torch.set_num_threads for the run.")
@click.option("--workers", default=2, show_default=True, type=int, help="Conversion worker processes.")
@click.option("--fresh", is_flag=True, help="Redo every step (default: reuse finished steps in --work).")
@click.option("--max-steps", type=click.IntRange(min=1),
              help="Smoke run: stop every training after this many optimiser steps.")
@click.option("--max-scenes", type=click.IntRange(min=1),
              help="Smoke run: every table, render and training batch takes at most this many scenes; the DDPM "
                   "subset, the fast-samplers table and the timed scenes half as many.")
@click.option("--bf16/--no-bf16", default=False, show_default=True, help="bfloat16 autocast in training (CUDA).")
def reproduce(root: Path, maps: Path | None, out: Path | None, work: Path | None, budget_minutes: float | None,
              seed: int | None, device: str, num_threads: int | None, workers: int, fresh: bool,
              profile_name: str, max_steps: int | None, max_scenes: int | None, bf16: bool) -> None:
    """Regenerate the reference results on real Argoverse 1 scenes."""
    from admbench.commands.invocation import command_line
    from admbench.pipeline import run_pipeline

    out = out if out is not None else Path("reports") / profile_name
    work = work if work is not None else Path("work") / out.name
    result = run_pipeline(root, maps, out, work=work, profile=profile_name, budget_minutes=budget_minutes,
                          seed=seed, device=device, num_threads=num_threads, workers=workers, resume=not fresh,
                          command=command_line(), max_steps=max_steps, max_scenes=max_scenes, bf16=bf16,
                          folder_option="--work")
    h = result.headline
    if h:
        click.echo(f"ADM minFDE {h['adm_minFDE']:.3f} m vs constant velocity {h['cv_minFDE']:.3f} m (val, K=6)")
    click.echo(f"wrote {result.report} in {result.total_seconds:.0f} s (work files under {result.work})")
