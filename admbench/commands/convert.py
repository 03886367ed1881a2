"""``admbench convert``: raw Argoverse 1 or 2 -> shards; ``admbench convert merge``: join partitions.

A click group that runs the conversion when called without a subcommand, so the common case
stays ``admbench convert --root R --maps M --out O`` while ``merge`` reads as its own verb.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from admbench.commands.options import click_options, flags_for_options, pop_options
from admbench.convert.convert import ConvertOptions
from admbench.errors import AdmbenchError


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
@click.option("--root", "roots", multiple=True, type=click.Path(path_type=Path),
              help="Argoverse 1 root (folders train/data, val/data, ...) or official .tar.gz archive(s); with "
                   "--dataset av2 an Argoverse 2 root (train/, val/, test/ of scenario folders) or one folder "
                   "of scenario folders (with --split NAME; without it, test when they have no futures); "
                   "repeatable, and several may follow one --root.")
@click.option("--maps", type=click.Path(path_type=Path), help="map_files directory (both cities; Argoverse 1 only).")
@click.option("--out", type=click.Path(path_type=Path), help="Shard directory to write.")
@click_options(ConvertOptions)
@click.pass_context
def convert(ctx: click.Context, roots: tuple[Path, ...], maps: Path | None, out: Path | None, **options: Any) -> None:
    """Convert Argoverse 1 CSVs + HD maps (or, --dataset av2, Argoverse 2 scenario folders) to
    Parquet/MCAP scene shards with a manifest.

    Rerunning the same command resumes: finished shards are verified (size + sha256) and kept.
    Extra paths after the options are taken as further roots (so `--root *.tar.gz` works).
    """
    if ctx.invoked_subcommand is not None:
        return
    roots = roots + tuple(Path(a) for a in ctx.meta.get("convert_extra_roots", []))
    from admbench.datasets.registry import get_dataset

    dataset = get_dataset(options.get("dataset") or ConvertOptions.dataset)
    if maps is None and not dataset.maps_in_scenes and roots:
        dataset.refuse_roots(roots)
    if not roots or out is None or (maps is None and not dataset.maps_in_scenes):
        raise click.UsageError("convert needs --root, --maps and --out (--dataset av2: --root and --out; "
                               "or the subcommand: merge)")
    from admbench.convert.convert import convert as run

    opts = pop_options(ConvertOptions, options)
    with flags_for_options(ctx):
        manifest = run(roots, maps, out, opts)
    name = ("manifest.json" if opts.num_partitions == 1
            else f"manifest.part-{opts.partition}-of-{opts.num_partitions}.json")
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
