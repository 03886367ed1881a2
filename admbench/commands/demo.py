"""``admbench demo``: a synthetic city through the whole pipeline (logic in admbench.pipeline)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.option("--out", default="admbench-demo", show_default=True, type=click.Path(path_type=Path, file_okay=False),
              help="Directory for everything: synthetic data, shards, runs, tables, submission, renders, report.md.")
@click.option("--quick", is_flag=True, help="A smaller city and budget (about 2 minutes on 2 CPU cores, for CI).")
@click.option("--budget-minutes", type=float, help="Wall-clock target (default: 9, or 1.5 with --quick).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the synthetic city.")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda[:N] or auto.")
@click.option("--num-threads", type=int, help="torch.set_num_threads for the run.")
@click.option("--fresh", is_flag=True, help="Redo every step (default: reuse finished steps in --out).")
def demo(out: Path, quick: bool, budget_minutes: float | None, seed: int, device: str, num_threads: int | None,
         fresh: bool) -> None:
    """Run the whole pipeline on a synthetic city."""
    from admbench.commands.invocation import command_line
    from admbench.pipeline import run_pipeline

    result = run_pipeline(out / "data" / "synthetic", None, out, profile="demo-quick" if quick else "demo",
                          budget_minutes=budget_minutes, synth_seed=seed, device=device, num_threads=num_threads,
                          resume=not fresh, command=command_line())
    h = result.headline
    if h:
        click.echo(f"ADM minFDE {h['adm_minFDE']:.3f} m vs constant velocity {h['cv_minFDE']:.3f} m (val, K=6)")
    click.echo(f"wrote {result.report} in {result.total_seconds:.0f} s")
