"""``admbench render``: one scene with a model's K forecasts, as PNG or MCAP (logic in admbench.render)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from admbench.commands.options import click_options, flags_for_options, pop_options
from admbench.inference.forecast import FRAMES
from admbench.inference.options import PredictOptions


@click.command()
@click.option("--checkpoint", required=True, help="Checkpoint (.pt), or 'cv' for constant velocity.")
@click.option("--shards", required=True, type=click.Path(path_type=Path), help="Shard directory (manifest.json).")
@click.option("--split", default="val", show_default=True, help="Shard split holding the scene.")
@click.option("--scene", "seq_id", required=True,
              help="Sequence id (AV1: the CSV file stem), or an Argoverse 2 scenario id (its UUID).")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="scene.png or scene.mcap.")
@click_options(PredictOptions, ["k", "sampler", "steps"])
@click.option("--frame", type=click.Choice(list(FRAMES)), default=FRAMES[0], show_default=True,
              help="PNG coordinates: HiVT scene frame or the city frame.")
@click_options(PredictOptions, ["seed", "device"])
def render(checkpoint: str, shards: Path, split: str, seq_id: str, out: Path, frame: str, **options: Any) -> None:
    """Render a scene with predictions to PNG or MCAP (Foxglove: /predictions)."""
    from admbench.render import render_checkpoint

    opts = pop_options(PredictOptions, options, batch_size=1)
    with flags_for_options():
        path = render_checkpoint(checkpoint, shards, seq_id, out, split=split, frame=frame, opts=opts)
    click.echo(f"wrote {path} ({path.stat().st_size:,} bytes)")
