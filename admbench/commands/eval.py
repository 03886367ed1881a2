"""``admbench eval``: run a checkpoint over a split and score it (logic in admbench.evaluation.evaluate)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Any

import click

from admbench.commands.options import click_options, flags_for_options, pop_options
from admbench.inference.options import PredictOptions


def command_line() -> str:
    """The exact command as typed (recorded beside every result). Outside the console script (click's
    test runner, a library caller) the command is rebuilt from the parsed click parameters."""
    entry = Path(sys.argv[0]) if sys.argv else Path()
    if entry.name == "admbench" or (entry.name == "__main__.py" and entry.parent.name == "admbench"):
        return "admbench " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    ctx = click.get_current_context(silent=True)
    if ctx is None:
        return "(library call)"
    words = ["admbench", *ctx.command_path.split()[1:]]
    for chain in reversed(list(_contexts(ctx))):
        for param in chain.command.params:
            value = chain.params.get(param.name)
            if value is None or value is False or value == () or not isinstance(param, click.Option | click.Argument):
                continue
            if isinstance(param, click.Argument):
                words.append(str(value))
                continue
            flag = param.opts[0]
            for v in value if isinstance(value, tuple) else (value,):
                words += [flag] if v is True else [flag, str(v)]
    return " ".join(shlex.quote(w) for w in words)


def _contexts(ctx: click.Context):
    while ctx is not None:
        yield ctx
        ctx = ctx.parent


@click.command("eval")
@click.option("--checkpoint", required=True, help="Checkpoint (.pt), or 'cv' for the constant-velocity baseline.")
@click.option("--shards", required=True, type=click.Path(path_type=Path), help="Shard directory (manifest.json).")
@click.option("--split", default="val", show_default=True, help="Shard split with futures (val, train, sample).")
@click.option("--maps", type=click.Path(path_type=Path), help="map_files directory: adds DAC, enables --noise-std.")
@click.option("--out", type=click.Path(path_type=Path), help="Write per_actor.parquet, summary.json, summary.md here.")
@click_options(PredictOptions)
def eval_(checkpoint: str, shards: Path, split: str, maps: Path | None, out: Path | None, **options: Any) -> None:
    """Evaluate a checkpoint on a split with the official Argoverse 1 metrics."""
    from admbench.evaluation.evaluate import evaluate_checkpoint
    from admbench.evaluation.outputs import summary_markdown

    opts = pop_options(PredictOptions, options)
    with flags_for_options():
        result = evaluate_checkpoint(checkpoint, shards, split, opts, maps=maps, out=out, command=command_line())
    click.echo(summary_markdown(result.summary), nl=False)
    if out is not None:
        click.echo(f"wrote {out / 'per_actor.parquet'}, {out / 'summary.json'}, {out / 'summary.md'}")
