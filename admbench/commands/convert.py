"""``admbench convert``: raw Argoverse 1 or 2 -> shards; ``admbench convert merge``: join partitions.

A click group that runs the conversion when called without a subcommand, so the common case
stays ``admbench convert --root R --maps M --out O`` while ``merge`` reads as its own verb.
"""

from __future__ import annotations

from pathlib import Path

import click

from admbench.errors import AdmbenchError


def _csv_list(value: str | None) -> list[str] | None:
    return None if value is None else [v.strip() for v in value.split(",") if v.strip()]


def _summary(manifest: dict) -> str:
    parts = []
    for split, s in manifest["splits"].items():
        parts.append(f"{split}: {s['num_scenes']} scenes in {len(s['shards'])} shard(s)"
                     + (f", {s['num_errors']} rejected (see {s['errors']})" if s["num_errors"] else ""))
    return "; ".join(parts)


class _ConvertGroup(click.Group):
    """A group whose bare positional arguments are further roots unless the first names a subcommand.

    This is what lets ``--root a.tar.gz b.tar.gz c.tar.gz`` (a shell glob) work beside ``merge``.
    """

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        # options may follow the extra roots (--root a b --maps M), but not a subcommand's own options
        ctx.allow_interspersed_args = not (args and args[0] in self.commands)
        rest = super().parse_args(ctx, args)
        protected = list(getattr(ctx, "_protected_args", []))
        if protected and protected[0] not in self.commands:
            ctx.meta["convert_extra_roots"] = [*protected, *ctx.args]
            ctx._protected_args, ctx.args = [], []
        return rest


@click.group(cls=_ConvertGroup, invoke_without_command=True)
@click.option("--dataset", type=click.Choice(["av1", "av2", "argoverse1", "argoverse2"]), default="av1",
              show_default=True, help="av1: CSVs + --maps; av2: <root>/<split>/<scenario_id>/ folders (maps inside).")
@click.option("--root", "roots", multiple=True, type=click.Path(path_type=Path),
              help="Argoverse 1 root (folders train/data, val/data, ...) or official .tar.gz archive(s); with "
                   "--dataset av2 an Argoverse 2 root (train/, val/, test/ of scenario folders); repeatable, "
                   "and several may follow one --root.")
@click.option("--maps", type=click.Path(path_type=Path), help="map_files directory (both cities; Argoverse 1 only).")
@click.option("--out", type=click.Path(path_type=Path), help="Shard directory to write.")
@click.option("--split", "splits", default=None,
              help="Comma-separated splits (train,val,test_obs,forecasting_sample or test,sample); default: all found.")
@click.option("--workers", type=int, default=1, show_default=True, help="Worker processes.")
@click.option("--shard-size", type=int, default=512, show_default=True, help="Scenes per shard (worker memory grows with it).")
@click.option("--num-partitions", type=int, default=1, show_default=True,
              help="Split the shards over this many independent runs (e.g. machines).")
@click.option("--partition", type=int, default=0, show_default=True, help="Which partition this run converts.")
@click.option("--format", "formats", default="parquet,mcap", show_default=True, help="Comma-separated: parquet, mcap.")
@click.option("--mcap-viz/--no-mcap-viz", default=True, show_default=True,
              help="Write the Foxglove channels (/scene/lanes, /scene/actors) into MCAP shards.")
@click.option("--on-error", type=click.Choice(["fail", "skip"]), default="fail", show_default=True,
              help="fail: stop at the first bad scene; skip: convert the rest and list rejects in errors.jsonl.")
@click.option("--overwrite", is_flag=True, help="Delete an existing run in --out and start over.")
@click.pass_context
def convert(ctx: click.Context, dataset: str, roots: tuple[Path, ...], maps: Path | None, out: Path | None,
            splits: str | None, workers: int, shard_size: int, num_partitions: int, partition: int, formats: str,
            mcap_viz: bool, on_error: str, overwrite: bool) -> None:
    """Convert Argoverse 1 CSVs + HD maps (or Argoverse 2 scenario folders) to Parquet/MCAP scene
    shards with a manifest.

    Rerunning the same command resumes: finished shards are verified (size + sha256) and kept.
    Extra paths after the options are taken as further roots (so `--root *.tar.gz` works).
    """
    if ctx.invoked_subcommand is not None:
        return
    roots = roots + tuple(Path(a) for a in ctx.meta.get("convert_extra_roots", []))
    av2 = dataset in ("av2", "argoverse2")
    if not roots or out is None or (maps is None and not av2):
        raise click.UsageError("convert needs --root, --maps and --out (--dataset av2: --root and --out; "
                               "or the subcommand: merge)")
    from admbench.convert.convert import convert as run

    manifest = run(roots, maps, out, splits=_csv_list(splits), workers=workers, shard_size=shard_size,
                   partition=(partition, num_partitions), formats=_csv_list(formats) or [], mcap_viz=mcap_viz,
                   on_error=on_error, overwrite=overwrite, dataset=dataset)
    name = "manifest.json" if num_partitions == 1 else f"manifest.part-{partition}-of-{num_partitions}.json"
    click.echo(f"{out / name}: {_summary(manifest)}")


@convert.command("merge")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), required=True, help="Directory for the merged manifest.json.")
def merge(inputs: tuple[Path, ...], out: Path) -> None:
    """Combine partial manifests (dirs or manifest.part-I-of-P.json files) into OUT/manifest.json."""
    from admbench.convert.convert import merge as run

    if not inputs:
        raise AdmbenchError("merge needs at least one partial manifest")
    manifest = run(inputs, out)
    click.echo(f"{out / 'manifest.json'}: {_summary(manifest)}")
