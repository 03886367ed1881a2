"""``admbench eval``: run a checkpoint over a split and score it (logic in admbench.evaluation.evaluate)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from admbench.commands.invocation import command_line
from admbench.commands.options import click_options, flags_for_options, pop_options
from admbench.inference.options import PredictOptions


@click.command("eval")
@click.option("--checkpoint", required=True, help="Checkpoint (.pt), or 'cv' for the constant-velocity baseline.")
@click.option("--shards", required=True, type=click.Path(path_type=Path), help="Shard directory (manifest.json).")
@click.option("--split", default="val", show_default=True, help="Shard split with futures (val, train, sample).")
@click.option("--maps", type=click.Path(path_type=Path),
              help="map_files directory (AV1: adds DAC, enables --noise-std) or the AV2 raw root (enables --noise-std).")
@click.option("--out", type=click.Path(path_type=Path), help="Write per_actor.parquet, summary.json, summary.md here.")
@click_options(PredictOptions)
def eval_(checkpoint: str, shards: Path, split: str, maps: Path | None, out: Path | None, **options: Any) -> None:
    """Evaluate a checkpoint on a split with the official metrics of the shards' dataset: Argoverse 1's
    (argoverse-api) or Argoverse 2's (av2's challenge script; focal tracks with gaps scored on their
    valid steps, docs/evaluation.md)."""
    from admbench.evaluation.evaluate import evaluate_checkpoint
    from admbench.evaluation.outputs import summary_markdown

    opts = pop_options(PredictOptions, options)
    with flags_for_options():
        result = evaluate_checkpoint(checkpoint, shards, split, opts, maps=maps, out=out, command=command_line())
    click.echo(summary_markdown(result.summary), nl=False)
    if out is not None:
        click.echo(f"wrote {out / 'per_actor.parquet'}, {out / 'summary.json'}, {out / 'summary.md'}")
