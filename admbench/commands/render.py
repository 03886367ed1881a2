"""``admbench render``: one scene with a model's K forecasts, as PNG or MCAP (logic in admbench.render)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.option("--checkpoint", required=True, help="Checkpoint (.pt), or 'cv' for constant velocity.")
@click.option("--shards", required=True, type=click.Path(path_type=Path), help="Shard directory (manifest.json).")
@click.option("--split", default="val", show_default=True, help="Shard split holding the scene.")
@click.option("--scene", "seq_id", required=True, type=int, help="Sequence id (the CSV file stem).")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="scene.png or scene.mcap.")
@click.option("--k", "k", default=6, show_default=True, type=int, help="Forecasts to draw.")
@click.option("--sampler", type=click.Choice(["adm", "ddpm", "ddim"]), help="Diffusion sampler (default: the model's).")
@click.option("--steps", type=int, help="Sampler steps (DDPM/DDIM).")
@click.option("--frame", type=click.Choice(["scene", "city"]), default="scene", show_default=True,
              help="PNG coordinates: HiVT scene frame or the city frame.")
@click.option("--seed", default=2022, show_default=True, type=int)
@click.option("--device", default="cpu", show_default=True)
def render(checkpoint: str, shards: Path, split: str, seq_id: int, out: Path, k: int, sampler: str | None,
           steps: int | None, frame: str, seed: int, device: str) -> None:
    """Render a scene with predictions to PNG or MCAP (Foxglove: /predictions)."""
    from admbench.render import render_checkpoint

    path = render_checkpoint(checkpoint, shards, seq_id, out, split=split, k=k, sampler=sampler, steps=steps,
                             frame=frame, seed=seed, device=device)
    click.echo(f"wrote {path} ({path.stat().st_size:,} bytes)")
