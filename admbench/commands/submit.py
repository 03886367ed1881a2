"""``admbench submit``: write an Argoverse 1 leaderboard h5 (from AV1 shards) or an Argoverse 2 challenge
Parquet (from AV2 shards) from a checkpoint; ``validate`` and ``score``
check a file of either benchmark, picking the format from the file itself: an HDF5 file is an
Argoverse 1 leaderboard file (admbench.submission.argoverse1_h5), a Parquet file an Argoverse 2
challenge file (admbench.submission.argoverse2_parquet).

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

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
PARQUET_MAGIC = b"PAR1"


def file_format(path: Path) -> str:
    """``"av1"`` (HDF5) or ``"av2"`` (Parquet), from the file's first bytes, else from its suffix (so that
    a missing file still gets its format's own message)."""
    if path.is_file():
        with path.open("rb") as fh:
            head = fh.read(8)
        if head.startswith(PARQUET_MAGIC):
            return "av2"
        if head == HDF5_SIGNATURE:
            return "av1"
    if path.suffix.lower() == ".parquet":
        return "av2"
    if path.suffix.lower() in (".h5", ".hdf5") or not path.exists():
        return "av1"
    raise AdmbenchError("neither an HDF5 file (Argoverse 1) nor a Parquet file (Argoverse 2)", path)


def _require_file(path: Path) -> None:
    """A submission to check must exist: the same one line (exit status 2) for either format."""
    if not path.exists():
        raise AdmbenchError("no such file", path)
    if not path.is_file():
        raise AdmbenchError("not a regular file (a submission is one .h5 or .parquet file)", path)


def _refuse(fmt: str, given: dict[str, object]) -> None:
    """One line for options that belong to the other benchmark's format."""
    used = [name for name, value in given.items() if value]
    if used:
        kind = "an Argoverse 2 Parquet" if fmt == "av2" else "an Argoverse 1 h5"
        raise AdmbenchError(f"{', '.join(used)} do(es) not apply to {kind} file")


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
        problems = _check_written(path, pred, shards, split, opts.k)
    click.echo(f"wrote {path} ({path.stat().st_size:,} bytes) for split {split!r}; command: {command_line()}")
    for p in problems:
        click.echo(f"warning: {p}", err=True)
    if pred.dataset == "argoverse2":
        click.echo("note: the Argoverse 2 server is gone too; score the test split locally with "
                   "`admbench submit score FILE --annotations` on the released test annotations.")
    else:
        click.echo("note: the Argoverse 1 test server is gone (EvalAI shut down); score locally with "
                   "`admbench submit score` on a split with futures.")


def _check_written(path: Path, pred: Any, shards: Path, split: str, modes: int) -> list[str]:
    """The validator's problems with the file just written (every scene of the split covered)."""
    if pred.dataset == "argoverse2":
        from admbench.submission.argoverse2_parquet import validate_submission_parquet
        from admbench.submission.predict import focal_tracks

        return validate_submission_parquet(path, focal_tracks(pred), num_modes=modes)
    from admbench.shards.shardset import ShardSet
    from admbench.submission.argoverse1_h5 import validate_submission

    return validate_submission(path, ShardSet.open(shards).seq_ids(split), num_modes=modes)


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
    from admbench.shards.shardset import ShardSet

    _require_file(file)
    fmt = file_format(file)
    if fmt == "av2":
        _refuse(fmt, {"--allow-no-probabilities": allow_no_probabilities})
        if shards is not None and annotations is not None:
            raise AdmbenchError("give --shards or --annotations, not both (each names what the file must cover)")
        _validate_av2(file, annotations, modes, shards, split)
        return
    _refuse(fmt, {"--annotations": annotations})
    from admbench.submission.argoverse1_h5 import validate_submission

    expected = ShardSet.open(shards).seq_ids(split) if shards is not None else None
    problems = validate_submission(file, expected, num_modes=modes, require_probabilities=not allow_no_probabilities)
    if problems:
        for p in problems:
            click.echo(f"{file}: {p}")
        click.get_current_context().exit(1)
    what = f"all {len(expected)} sequences of {split!r}" if expected is not None else "sequence ids not checked"
    click.echo(f"{file}: valid ({what})")


def shard_focal_tracks(shards: Path, split: str) -> dict[str, set[str]]:
    """``{scenario_id: {focal track id}}`` of an Argoverse 2 shard split: what a submission for it covers."""
    from admbench.shards.shardset import ShardSet

    shardset = ShardSet.open(shards)
    if shardset.options.dataset != "argoverse2":
        raise AdmbenchError(f"holds {shardset.options.dataset} shards; an Argoverse 2 submission needs "
                            "Argoverse 2 shards", shards)
    return {str(s.scenario_id): {str(s.track_ids[s.agent_index])} for s in shardset.iter_scenes(split)}


def _validate_av2(file: Path, annotations: Path | None, modes: int, shards: Path | None = None,
                  split: str = "test") -> None:
    from admbench.submission.argoverse2_parquet import read_annotations, validate_submission_parquet

    if not file.is_file():
        raise AdmbenchError("no such file", file)
    expected = None
    if annotations is not None:
        expected, source = read_annotations(annotations).focal(), str(annotations)
    elif shards is not None:
        expected, source = shard_focal_tracks(shards, split), f"split {split!r} of {shards}"
    problems = validate_submission_parquet(file, expected, num_modes=modes)
    if problems:
        for p in problems:
            click.echo(f"{file}: {p}")
        click.get_current_context().exit(1)
    what = (f"all {len(expected)} scenarios of {source}" if expected is not None
            else "scenario ids not checked: give --shards DIR --split test, or --annotations")
    click.echo(f"{file}: valid Argoverse 2 submission, {modes} modes per track ({what})")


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
    fmt = file_format(file)
    if fmt == "av2":
        _refuse(fmt, {"--shards": shards, "--maps": maps})
        _score_av2(file, annotations, modes)
        return
    _refuse(fmt, {"--annotations": annotations})
    if shards is None:
        raise AdmbenchError("scoring an Argoverse 1 h5 file needs --shards (a shard directory with futures)")
    from admbench.maps.load import load_city_maps
    from admbench.submission.argoverse1_h5 import score_submission

    results = score_submission(file, shards, split, city_maps=load_city_maps(maps), num_modes=modes)
    names = list(next(iter(results.values())))
    click.echo("| K | " + " | ".join(names) + " |")
    click.echo("|---|" + "---|" * len(names))
    for k, vals in results.items():
        click.echo(f"| {k} | " + " | ".join(f"{vals[n]:.4f}" for n in names) + " |")


def _score_av2(file: Path, annotations: Path | None, modes: int) -> None:
    from admbench.metrics.argoverse2 import QCNET_COLUMN, challenge_round
    from admbench.submission.argoverse2_parquet import score_submission_parquet

    if annotations is None:
        raise AdmbenchError("scoring an Argoverse 2 file needs --annotations (scenario_id, track_id, "
                            "is_focal_track, gt_trajectory_x, gt_trajectory_y)", file)
    results, notes = score_submission_parquet(file, annotations, num_modes=modes)
    qcnet = results.pop(QCNET_COLUMN[0])
    click.echo("| " + " | ".join(results) + " |")
    click.echo("|" + "---|" * len(results))
    click.echo("| " + " | ".join(f"{challenge_round(v):.4f}" for v in results.values()) + " |")
    click.echo(f"minADE is the challenge's (smallest ADE of the K); QCNet's reading, the ADE of the "
               f"min-FDE mode: {QCNET_COLUMN[0]} = {challenge_round(qcnet):.4f}")
    for note in notes:
        click.echo(f"note: {note}", err=True)
