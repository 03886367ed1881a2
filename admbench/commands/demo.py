"""``admbench demo``: a synthetic city through the whole pipeline (logic in admbench.pipeline)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.option("--out", default="admbench-demo", show_default=True, type=click.Path(path_type=Path, file_okay=False),
              help="Directory for everything: synthetic data, shards, runs, tables, submission, renders, report.md.")
@click.option("--quick", is_flag=True, help="A smaller city and a 1.5-minute budget (about 2 minutes on 2 CPU "
              "cores; a smoke test for CI, not a result).")
@click.option("--budget-minutes", type=float, help="Fit the training to this wall-clock target instead of the "
              "pinned steps (default: pinned, the same training on every machine).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the synthetic city.")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda[:N] or auto.")
@click.option("--num-threads", type=int, help="torch.set_num_threads for the run.")
@click.option("--fresh", is_flag=True, help="Redo every step (default: reuse finished steps in --out).")
@click.option("--dataset", type=click.Choice(["av1", "av2"]), default="av1", show_default=True,
              help="av1: the synthetic city in Argoverse 1's format; av2: in Argoverse 2's (50 observed + 60 "
              "future steps, a smaller city, the challenge Parquet as submission).")
def demo(out: Path, quick: bool, budget_minutes: float | None, seed: int, device: str, num_threads: int | None,
         fresh: bool, dataset: str) -> None:
    """Run the whole pipeline on a synthetic city: about 25 minutes on an idle 2-core CPU.

    The training steps and torch threads are pinned, so the result does not depend on the speed or
    load of the machine. Everything goes to --out: report.md, tables/, renders/, submission/,
    shards/, runs/."""
    from admbench.commands.invocation import command_line
    from admbench.pipeline import run_pipeline

    profile = ("demo-quick" if quick else "demo") if dataset == "av1" else ("demo-av2-quick" if quick else "demo-av2")
    result = run_pipeline(out / "data" / "synthetic", None, out, profile=profile,
                          budget_minutes=budget_minutes, synth_seed=seed, device=device, num_threads=num_threads,
                          resume=not fresh, command=command_line())
    h = result.headline
    if h:
        click.echo(f"ADM minFDE {h['adm_minFDE']:.3f} m vs constant velocity {h['cv_minFDE']:.3f} m (val, K=6"
                   + (")" if dataset == "av1" else ", Argoverse 2 definitions)"))
    click.echo(f"wrote {result.report} in {result.total_seconds:.0f} s")
