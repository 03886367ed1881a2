"""The two Argoverse 2 map-archive readers timed on the same files
(``python -m benchmarks.av2_map_readers ROOT [--maps 400] [--rounds 4]``).

``read_plain_map`` (msgspec, polylines decoded as one flat array) against Python's ``json`` with
``parse_json_map`` (the reader that names every defect), over the first ``--maps`` map archives
under an Argoverse 2 root, in one process, the two alternated round by round so that a change of
load hits both. Prints the machine, the ms per archive of each round and the saving a full-size
conversion gets from the fast reader (249,880 scenarios, one archive each). The files are read into
memory first: the figures are parsing alone.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import click

from admbench.core.provenance import cpu_name
from admbench.maps.argoverse2_json import parse_json_map
from admbench.maps.argoverse2_plain import read_plain_map

FULL_SIZE_SCENARIOS = 249_880  # Argoverse 2's train + val + test scenarios
CELL_SIZE = 10.0


def time_readers(files: list[Path], rounds: int) -> dict[str, list[float]]:
    """ms per archive of each reader, one entry a round, the order swapped every round."""
    datas = [(str(f), f.read_bytes()) for f in files]

    def fast() -> None:
        for name, data in datas:
            if read_plain_map(data, name, CELL_SIZE) is None:
                raise click.ClickException(f"{name}: not in the official layout (the fast reader declined it)")

    def plain_json() -> None:
        for name, data in datas:
            parse_json_map(json.loads(data), name, CELL_SIZE)

    out: dict[str, list[float]] = {"msgspec": [], "json": []}
    for r in range(rounds):
        order = [("msgspec", fast), ("json", plain_json)]
        for name, fn in order if r % 2 == 0 else order[::-1]:
            start = time.perf_counter()
            fn()
            out[name].append((time.perf_counter() - start) / len(datas) * 1e3)
    return out


@click.command()
@click.argument("root", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--maps", "count", default=400, show_default=True, help="Map archives timed.")
@click.option("--rounds", default=4, show_default=True, help="Rounds of each reader, alternated.")
def main(root: Path, count: int, rounds: int) -> None:
    files = sorted(root.glob("*/*/log_map_archive_*.json"))[:count]
    if not files:
        raise click.ClickException(f"{root}: no <split>/<scenario>/log_map_archive_*.json here")
    load = os.getloadavg()
    ms = time_readers(files, rounds)
    best = {k: min(v) for k, v in ms.items()}
    saved = (best["json"] - best["msgspec"]) * FULL_SIZE_SCENARIOS / 1e3
    click.echo(f"machine: {cpu_name()}, {os.cpu_count()} cores, load average "
               f"{load[0]:.2f} before, {os.getloadavg()[0]:.2f} after; {len(files)} archives, {rounds} rounds")
    for name, values in ms.items():
        click.echo(f"{name:8s} ms per archive: " + " / ".join(f"{v:.2f}" for v in values))
    click.echo(f"full size ({FULL_SIZE_SCENARIOS:,} archives): the fast reader saves {saved:.0f} CPU seconds "
               f"(best rounds: {best['msgspec']:.2f} against {best['json']:.2f} ms)")


if __name__ == "__main__":
    main()
