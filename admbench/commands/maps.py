"""``admbench maps info|query``: look inside an Argoverse 1 map directory (logic in converters.hdmap)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click

from admbench.commands.suggest import SuggestingGroup
from admbench.scene.contract import RADIUS

_MAPS = click.option("--maps", "maps_dir", required=True, type=click.Path(path_type=Path),
                     help="Directory holding the map files (e.g. <argoverse1>/map_files).")


@click.group(cls=SuggestingGroup)
def maps() -> None:
    """Inspect and query Argoverse 1 HD maps."""


@maps.command()
@_MAPS
@click.option("--city", type=click.Choice(["PIT", "MIA"]), multiple=True,
              help="Only this city (repeatable); default: every city present.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object per city instead of text.")
def info(maps_dir: Path, city: tuple[str, ...], as_json: bool) -> None:
    """Per city: lanes, extent, attribute counts, drivable pixels and load time."""
    from admbench.errors import AdmbenchError
    from admbench.maps.hdmap import HDMap, city_summary, format_summary

    hd = HDMap(maps_dir)
    cities = list(city) or hd.present_cities()
    if not cities:
        raise AdmbenchError("no complete city (six map files) found", maps_dir)
    hd.require_complete(cities)
    for name in cities:
        t0 = time.perf_counter()
        cm = hd[name]
        summary = city_summary(cm) | {"load_seconds": round(time.perf_counter() - t0, 3)}
        if as_json:
            click.echo(json.dumps(summary))
        else:
            click.echo(format_summary(summary) + f"\n  loaded in         {summary['load_seconds']:.2f} s")


@maps.command()
@_MAPS
@click.option("--city", required=True, type=click.Choice(["PIT", "MIA"]))
@click.option("--x", "x", required=True, type=float, help="Query x, city frame (m).")
@click.option("--y", "y", required=True, type=float, help="Query y, city frame (m).")
@click.option("--radius", default=RADIUS, show_default=True, type=float,
              help="Half side of the query square (query_search_range_manhattan).")
def query(maps_dir: Path, city: str, x: float, y: float, radius: float) -> None:
    """Lane ids whose halluc bbox overlaps [x-r, x+r] x [y-r, y+r], one per line, ascending."""
    import numpy as np

    from admbench.maps.hdmap import HDMap

    ids = np.sort(HDMap(maps_dir)[city].lane_ids_in_xy_bbox(x, y, radius))
    click.echo("\n".join(str(i) for i in ids.tolist()))


@maps.command()
@_MAPS
@click.option("--city", type=click.Choice(["PIT", "MIA"]), default="MIA", show_default=True)
@click.option("--radius", default=RADIUS, show_default=True, type=float)
@click.option("--quick", is_flag=True, help="1/20 of the timing loops (a smoke run, noisier figures).")
def bench(maps_dir: Path, city: str, radius: float, quick: bool) -> None:
    """Time loading, the lane box query (beside the official per-point rule) and the drivable-area test."""
    from admbench.bench.maps import run

    for line in run(maps_dir, city, radius, quick=quick):
        click.echo(line)
