"""``admbench submit``: write an Argoverse 1 leaderboard h5 (from AV1 shards) or an Argoverse 2 challenge
Parquet (from AV2 shards) from a checkpoint; ``validate`` and ``score``
check a file of either benchmark, picking the format from the file itself: an HDF5 file is an
Argoverse 1 leaderboard file (admbench.submission.argoverse1_h5), a Parquet file an Argoverse 2
challenge file (admbench.submission.argoverse2_parquet); each is a
:class:`~admbench.submission.formats.Submission`.

Both EvalAI servers are gone. Argoverse 1 files are scored locally against a split that has futures;
Argoverse 2 files against the released test annotations (``--annotations``), as the challenge did."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from admbench.commands.invocation import command_line
from admbench.commands.options import click_options, flags_for_options, pop_options
from admbench.commands.suggest import SuggestingGroup
from admbench.errors import AdmbenchError
from admbench.inference.options import PredictOptions
from admbench.submission.formats import for_dataset, for_file


def _require_file(path: Path) -> None:
    """A submission to check must exist: the same one line (exit status 2) for either format."""
    if not path.exists():
        raise AdmbenchError("no such file", path)
    if not path.is_file():
        raise AdmbenchError("not a regular file (a submission is one .h5 or .parquet file)", path)



@click.group(cls=SuggestingGroup, invoke_without_command=True)
@click.option("--checkpoint", help="Checkpoint to predict with (or 'cv').")
@click.option("--shards", type=click.Path(path_type=Path), help="Shard directory (manifest.json).")
@click.option("--split", default="test", show_default=True, help="Split to predict (test for the leaderboard).")
@click.option("--out", type=click.Path(path_type=Path),
              help="The file to write: .h5 (Argoverse 1 shards) or .parquet (Argoverse 2 shards).")
@click_options(PredictOptions, ["sampler", "steps", "k", "seed", "batch_size", "device"])
@click.pass_context
def submit(ctx: click.Context, checkpoint: str | None, shards: Path | None, split: str, out: Path | None,
           **options: Any) -> None:
    """Write a leaderboard h5 (Argoverse 1) or challenge Parquet (Argoverse 2); validate and score either."""
    if ctx.invoked_subcommand is not None:
        return
    from admbench.submission.predict import checkpoint_predictions, write_predictions

    missing = [n for n, v in (("--checkpoint", checkpoint), ("--shards", shards), ("--out", out)) if v is None]
    if missing:
        raise AdmbenchError(f"admbench submit needs {', '.join(missing)} (or a subcommand: validate, score)")
    from admbench.core.lock import output_lock

    opts = pop_options(PredictOptions, options)
    with output_lock(out, "admbench submit"):
        with flags_for_options(ctx):
            pred = checkpoint_predictions(checkpoint, shards, split, opts, out=out)
        path = write_predictions(pred, out)
        problems = for_dataset(pred.dataset).written_problems(path, pred, shards, split, opts.k)
    click.echo(f"wrote {path} ({path.stat().st_size:,} bytes) for split {split!r}; command: {command_line()}")
    for p in problems:
        click.echo(f"warning: {p}", err=True)
    click.echo(for_dataset(pred.dataset).server_note)


@submit.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--shards", type=click.Path(path_type=Path),
              help="Check coverage against this shard directory's split: its sequence ids (Argoverse 1), or its "
                   "scenarios' focal tracks (Argoverse 2).")
@click.option("--split", default="test", show_default=True, help="The shard split the file must cover.")
@click.option("--modes", default=6, show_default=True, type=int, help="Trajectories required per sequence.")
@click.option("--allow-no-probabilities", is_flag=True, help="Argoverse 1: accept a 3-column file without probabilities.")
@click.option("--annotations", type=click.Path(path_type=Path),
              help="Argoverse 2: check scenarios and focal tracks against this annotation Parquet.")
def validate(file: Path, shards: Path | None, split: str, modes: int, allow_no_probabilities: bool,
             annotations: Path | None) -> None:
    """Check a submission file (h5: Argoverse 1, Parquet: Argoverse 2); print each problem (exit status 1
    when there are any)."""
    _require_file(file)
    fmt = for_file(file)
    given = {"--annotations": annotations, "--allow-no-probabilities": allow_no_probabilities}
    fmt.refuse({name: value for name, value in given.items() if name in fmt.validate_refuses})
    expected, source = fmt.coverage(shards, split, annotations)
    problems = fmt.validate(file, expected, modes, allow_no_probabilities=allow_no_probabilities)
    if problems:
        for p in problems:
            click.echo(f"{file}: {p}")
        click.get_current_context().exit(1)
    click.echo(f"{file}: {fmt.valid_line(expected, source, split, modes)}")


@submit.command()
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--shards", type=click.Path(path_type=Path), help="Argoverse 1: shard directory with the split's futures.")
@click.option("--split", default="val", show_default=True, help="Argoverse 1: a split with futures.")
@click.option("--maps", type=click.Path(path_type=Path), help="Argoverse 1: map_files directory, adds DAC.")
@click.option("--annotations", type=click.Path(path_type=Path),
              help="Argoverse 2: the annotation Parquet (the released test annotations).")
@click.option("--modes", default=6, show_default=True, type=int)
def score(file: Path, shards: Path | None, split: str, maps: Path | None, annotations: Path | None,
          modes: int) -> None:
    """Score a submission file locally: an Argoverse 1 h5 against the focal agents' futures of a split,
    an Argoverse 2 Parquet against annotations (the challenge's columns, 4 decimals)."""
    _require_file(file)
    fmt = for_file(file)
    given = {"--shards": shards, "--maps": maps, "--annotations": annotations}
    fmt.refuse({name: value for name, value in given.items() if name in fmt.score_refuses})
    lines, notes = fmt.score(file, shards=shards, split=split, maps=maps, annotations=annotations, modes=modes)
    for line in lines:
        click.echo(line)
    for note in notes:
        click.echo(f"note: {note}", err=True)
