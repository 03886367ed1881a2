"""``admbench demo``: a synthetic city through the whole pipeline (logic in admbench.pipeline)."""

from __future__ import annotations

from pathlib import Path

import click

PROFILES = {("av1", False): "demo", ("av1", True): "demo-quick", ("av2", False): "demo-av2",
            ("av2", True): "demo-av2-quick"}


def default_out(dataset: str, quick: bool) -> Path:
    """Each dataset and profile has its own folder, so that no demo overwrites another's."""
    return Path(f"admbench-{PROFILES[dataset, quick]}")


@click.command()
@click.option("--out", type=click.Path(path_type=Path, file_okay=False),
              help="Directory for everything: synthetic data, shards, runs, tables, submission, renders, report.md "
              "[default: admbench-demo, admbench-demo-quick, admbench-demo-av2 or admbench-demo-av2-quick]. "
              "It records the run that made it and is never reused for another (--fresh replaces it).")
@click.option("--quick", is_flag=True, help="A smaller city and fewer steps: a smoke test of every step, "
              "not a result.")
@click.option("--budget-minutes", type=float, help="Fit the training to this wall-clock target instead of the "
              "pinned steps (default: pinned, the same training on every machine).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the synthetic city.")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda[:N] or auto.")
@click.option("--num-threads", type=int, help="torch.set_num_threads for the run.")
@click.option("--fresh", is_flag=True, help="Redo every step (default: reuse finished steps in --out).")
@click.option("--dataset", type=click.Choice(["av1", "av2"]), default="av1", show_default=True,
              help="av1: the synthetic city in Argoverse 1's format; av2: in Argoverse 2's (50 observed + 60 "
              "future steps, a smaller city, the challenge Parquet as submission).")
def demo(out: Path | None, quick: bool, budget_minutes: float | None, seed: int, device: str,
         num_threads: int | None, fresh: bool, dataset: str) -> None:
    """Run the whole pipeline on a synthetic city.

    The training steps and torch threads are pinned, so the training is the same on a slow or a busy
    machine; the numbers can still differ by a few percent between CPU models (their float kernels
    differ). Every step reports its progress; running the command again reuses the finished steps.
    Everything goes to --out: report.md, tables/, renders/, submission/, shards/, runs/."""
    from admbench.commands.invocation import command_line
    from admbench.core.progress import fmt_duration
    from admbench.datasets.registry import get_dataset
    from admbench.pipeline import run_pipeline

    out = out if out is not None else default_out(dataset, quick)
    result = run_pipeline(out / "data" / "synthetic", None, out, profile=PROFILES[dataset, quick],
                          budget_minutes=budget_minutes, synth_seed=seed, device=device, num_threads=num_threads,
                          resume=not fresh, command=command_line(), folder_option="--out")
    h = result.headline
    adapter = get_dataset(dataset)
    if h:
        click.echo(f"ADM minFDE {h['adm_minFDE']:.3f} m vs constant velocity {h['cv_minFDE']:.3f} m (val, K=6"
                   + (")" if adapter.reference_metrics else f", {adapter.title} definitions)")
                   + (": a smoke test, not a result" if quick else ""))
    reused = sum(r.status == "reused" for r in result.steps)
    click.echo(f"wrote {result.report}: the run took {fmt_duration(result.total_seconds)}"
               + (f" ({reused} steps reused; this call {fmt_duration(result.invocation_seconds)})" if reused else ""))
