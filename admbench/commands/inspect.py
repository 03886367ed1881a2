"""``admbench inspect PATH``: summarise raw inputs (converters.inspect_raw) or shards (converters.shard_inspect)."""

from __future__ import annotations

from pathlib import Path

import click


@click.command()
@click.argument("path", type=click.Path(path_type=Path))
@click.option("--verify", is_flag=True,
              help="Shards: check sizes, hashes and every scene. Raw inputs (always read in full): "
                   "go on past bad scenes and list them all.")
@click.option("--scene", "scene", type=int, default=None, metavar="SEQ_ID",
              help="Describe this one scenario in detail.")
def inspect(path: Path, verify: bool, scene: int | None) -> None:
    """Summarise a CSV, a split folder, a .tar.gz archive, an Argoverse root, or a shard directory."""
    from admbench.shards.shardset import looks_like_shard_dir

    if looks_like_shard_dir(path):
        from admbench.shards.inspect import inspect_shards

        click.echo(inspect_shards(path, verify, scene))
        return
    from admbench.datasets.argoverse1.inspect_raw import inspect_raw

    report = inspect_raw(path, verify=verify, scene=scene)
    click.echo(report.text)
    report.raise_if_problems()
