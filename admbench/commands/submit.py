"""``admbench submit``: write an Argoverse 1 leaderboard h5 from a checkpoint; ``validate`` and ``score``
check one (logic in admbench.submission).

The EvalAI server that scored these files is gone; the file remains the format Argoverse 1 code
exchanges, and ``score`` scores one locally against a split that has futures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from admbench.commands.invocation import command_line
from admbench.commands.options import click_options, flags_for_options, pop_options
from admbench.inference.options import PredictOptions


@click.group(invoke_without_command=True)
@click.option("--checkpoint", help="Checkpoint to predict with (or 'cv').")
@click.option("--shards", type=click.Path(path_type=Path), help="Shard directory (manifest.json).")
@click.option("--split", default="test", show_default=True, help="Split to predict (test for the leaderboard).")
@click.option("--out", type=click.Path(path_type=Path), help="The .h5 file to write.")
@click_options(PredictOptions, ["sampler", "steps", "k", "seed", "batch_size", "device"])
@click.pass_context
def submit(ctx: click.Context, checkpoint: str | None, shards: Path | None, split: str, out: Path | None,
           **options: Any) -> None:
    """Write, validate and score Argoverse 1 leaderboard h5 files."""
    if ctx.invoked_subcommand is not None:
        return
    from admbench.errors import AdmbenchError
    from admbench.shards.catalog import manifest_seq_ids
    from admbench.submission.argoverse1_h5 import validate_submission
    from admbench.submission.predict import write_submission_for_checkpoint

    missing = [n for n, v in (("--checkpoint", checkpoint), ("--shards", shards), ("--out", out)) if v is None]
    if missing:
        raise AdmbenchError(f"admbench submit needs {', '.join(missing)} (or a subcommand: validate, score)")
    opts = pop_options(PredictOptions, options)
    with flags_for_options(ctx):
        path = write_submission_for_checkpoint(checkpoint, shards, out, split=split, opts=opts)
    problems = validate_submission(path, manifest_seq_ids(shards, split), num_modes=opts.k)
    click.echo(f"wrote {path} ({path.stat().st_size:,} bytes) for split {split!r}; command: {command_line()}")
    for p in problems:
        click.echo(f"warning: {p}", err=True)
    click.echo("note: the Argoverse 1 test server is gone (EvalAI shut down); score locally with "
               "`admbench submit score` on a split with futures.")


@submit.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--shards", type=click.Path(path_type=Path), help="Check sequence ids against this shard directory.")
@click.option("--split", default="test", show_default=True)
@click.option("--modes", default=6, show_default=True, type=int, help="Trajectories required per sequence.")
@click.option("--allow-no-probabilities", is_flag=True, help="Accept a 3-column file without probabilities.")
def validate(file: Path, shards: Path | None, split: str, modes: int, allow_no_probabilities: bool) -> None:
    """Check a submission file; print each problem (exit status 1 when there are any)."""
    from admbench.shards.catalog import manifest_seq_ids
    from admbench.submission.argoverse1_h5 import validate_submission

    expected = manifest_seq_ids(shards, split) if shards is not None else None
    problems = validate_submission(file, expected, num_modes=modes, require_probabilities=not allow_no_probabilities)
    if problems:
        for p in problems:
            click.echo(f"{file}: {p}")
        click.get_current_context().exit(1)
    what = f"all {len(expected)} sequences of {split!r}" if expected is not None else "sequence ids not checked"
    click.echo(f"{file}: valid ({what})")


@submit.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--shards", required=True, type=click.Path(path_type=Path))
@click.option("--split", default="val", show_default=True, help="A split with futures.")
@click.option("--maps", type=click.Path(path_type=Path), help="map_files directory: adds DAC.")
@click.option("--modes", default=6, show_default=True, type=int)
def score(file: Path, shards: Path, split: str, maps: Path | None, modes: int) -> None:
    """Score a submission file locally against the focal agents' futures of a split."""
    from admbench.maps.load import load_city_maps
    from admbench.submission.argoverse1_h5 import score_submission

    results = score_submission(file, shards, split, city_maps=load_city_maps(maps), num_modes=modes)
    names = list(next(iter(results.values())))
    click.echo("| K | " + " | ".join(names) + " |")
    click.echo("|---|" + "---|" * len(names))
    for k, vals in results.items():
        click.echo(f"| {k} | " + " | ".join(f"{vals[n]:.4f}" for n in names) + " |")
