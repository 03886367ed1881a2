"""``admbench inspect PATH``: summarise raw Argoverse 1 or 2 inputs, or shards (admbench.shards.inspect)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.argument("path", type=click.Path(path_type=Path))
@click.option("--verify", is_flag=True,
              help="Shards: check sizes, hashes and every scene. Raw inputs (always read in full): "
                   "go on past bad scenes and list them all.")
@click.option("--scene", "scene", type=int, default=None, metavar="SEQ_ID",
              help="Describe this one scenario in detail (AV2: the seq id is the UUID's first 15 hex digits).")
def inspect(path: Path, verify: bool, scene: int | None) -> None:
    """Summarise raw data or a shard directory: Argoverse 1 (a CSV, a split folder, a .tar.gz archive, a
    root) or Argoverse 2 (a root, a split folder or plain folder of scenario folders, one scenario folder)."""
    from admbench.shards.shardset import looks_like_shard_dir

    if looks_like_shard_dir(path):
        from admbench.shards.inspect import inspect_shards

        click.echo(inspect_shards(path, verify, scene))
        return
    from admbench.datasets.registry import raw_dataset

    report = raw_dataset(path).inspect_raw(path, verify=verify, scene=scene)
    click.echo(report.text)
    report.raise_if_problems()
