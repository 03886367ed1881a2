"""``admbench synth``: write a synthetic Argoverse 1 or 2 root (logic in admbench.datasets.synth)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click


@click.command()
@click.option("--out", required=True, type=click.Path(path_type=Path, file_okay=False),
              help="Root to create: map_files/, train/data, val/data, test_obs/data (av2: train/, val/, test/).")
@click.option("--format", "fmt", type=click.Choice(["av1", "av2"]), default="av1", show_default=True,
              help="av1: Argoverse 1 CSVs + city maps; av2: Argoverse 2 scenario folders (Parquet + map JSON).")
@click.option("--scenes", default=2000, show_default=True, type=click.IntRange(min=1),
              help="Scenes over all splits.")
@click.option("--seed", default=0, show_default=True, type=int, help="Same seed, same bytes.")
@click.option("--val-fraction", default=0.2, show_default=True, type=click.FloatRange(0.0, 1.0),
              help="Share of scenes in val/data.")
@click.option("--test-fraction", default=0.1, show_default=True, type=click.FloatRange(0.0, 1.0),
              help="Share of scenes in test_obs/data (first 20 timestamps only).")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1),
              help="Processes simulating and writing batches (output does not depend on it).")
@click.option("--focal-gaps", default=0.0, show_default=True, type=click.FloatRange(0.0, 1.0),
              help="av2: share of scenarios whose focal track misses steps (at the end or in the middle), "
                   "as some real train/val files do.")
@click.option("--overwrite", is_flag=True, help="Replace a non-empty --out (only once the new root is complete).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def synth(out: Path, fmt: str, scenes: int, seed: int, val_fraction: float, test_fraction: float, workers: int,
          focal_gaps: float, overwrite: bool, as_json: bool) -> None:
    """Write a synthetic city in the exact Argoverse 1 (or, --format av2, Argoverse 2) on-disk formats."""
    from admbench.datasets.synth import write_synthetic_root
    from admbench.errors import AdmbenchError

    train = 1.0 - val_fraction - test_fraction
    if train < -1e-9:
        raise AdmbenchError(f"--val-fraction + --test-fraction = {val_fraction + test_fraction:g} exceeds 1")
    t0 = time.perf_counter()
    summary = write_synthetic_root(out, scenes, seed, (max(train, 0.0), val_fraction, test_fraction),
                                   overwrite=overwrite, progress=not as_json, workers=workers, fmt=fmt,
                                   focal_gaps=focal_gaps)
    seconds = time.perf_counter() - t0
    if as_json:
        click.echo(json.dumps(summary | {"seconds": round(seconds, 3)}))
        return
    splits = ", ".join(f"{k} {v}" for k, v in summary["splits"].items())
    click.echo(f"wrote {summary['root']}: {scenes} scenes ({splits}), {len(summary['map_files'])} map files, "
               f"{summary['rows']:,} rows, {summary['bytes'] / 1e6:.1f} MB in {seconds:.1f} s"
               + (f"; {summary['focal_gaps']} focal track(s) with gaps" if summary.get("focal_gaps") else ""))
