"""``admbench spread``: how much the tables move between runs that differ in their seed
(logic in admbench.reports.spread)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.argument("runs", nargs=-1, required=True, type=click.Path(path_type=Path, exists=True, file_okay=False))
@click.option("--out", required=True, type=click.Path(path_type=Path),
              help="Output stem: writes OUT.md (minFDE, minFDE@1, MR, smooth_m, ms) and OUT.csv (every metric).")
def spread(runs: tuple[Path, ...], out: Path) -> None:
    """Compare the tables of pipeline output folders (e.g. two `reproduce --seed` runs)."""
    from admbench.reports.spread import write_spread

    md, csv_path = write_spread(list(runs), out)
    click.echo(f"wrote {md} and {csv_path}")
