"""What ``admbench inspect`` says about raw Argoverse 2 inputs: a root, a split folder, a plain folder
of scenario folders, or one scenario folder.

Every scenario is read by the converter's own reader (:class:`~admbench.datasets.argoverse2.load.
ScenarioFolder`: the scenario Parquet, then the map archive), so inspecting validates
what converting will: without ``--verify`` the first bad scenario stops the run (one line, exit 2);
with ``--verify`` every one is read, the summary printed, then each bad one listed before exiting 2.
Per split: scenarios, cities, tracks, focal-track completeness (complete, with gaps, of those
without a row at the last observed step, whose future the framing masks: docs/readers.md), and the
map archives (lanes per map, lanes without a ``centerline`` key, which get av2's).
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from admbench.datasets.argoverse2.layout import (
    SPLITS,
    Av2SplitSource,
    discover_av2_sources,
    has_futures,
    is_scenario_folder_set,
)
from admbench.datasets.argoverse2.load import ScenarioFolder
from admbench.datasets.argoverse2.scenario import seq_id_of
from admbench.errors import AdmbenchError
from admbench.scene.spec import ARGOVERSE2


@dataclass
class Av2SplitSummary:
    """A split's scenarios in aggregate (and, with keep_going, the ones that failed)."""

    split: str
    location: str
    num_scenes: int = 0
    cities: Counter[str] = field(default_factory=Counter)
    tracks: list[int] = field(default_factory=list)
    focal_steps: list[int] = field(default_factory=list)  # the focal track's rows
    focal_gapped: int = 0  # focal tracks missing a step of the file's window
    focal_without_now: int = 0  # ... among them, without a row at the last observed step
    lanes: list[int] = field(default_factory=list)
    maps_without_centerlines: int = 0  # archives with at least one lane lacking the key
    num_bytes: int = 0
    seconds: float = 0.0
    scenario_ids: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)


def summarise_av2_split(source: Av2SplitSource, *, keep_going: bool = False, progress: bool = True) -> Av2SplitSummary:
    """Read every scenario of ``source`` (Parquet and map) and aggregate; raise on the first bad one
    unless ``keep_going``, which collects each problem instead."""
    out = Av2SplitSummary(source.split, str(source.location))
    width = ARGOVERSE2.num_history if source.split == "test" else ARGOVERSE2.num_steps
    start = time.perf_counter()
    refs = tqdm(list(source.iter_files()), desc=f"reading {source.split}", unit=" scenes",
                disable=None if progress else True, file=sys.stderr, leave=False)
    for ref in refs:
        try:
            folder = ScenarioFolder(ref.name, source.split)
            s = folder.scenario()
            amap = folder.log_map()
        except AdmbenchError as exc:
            if not keep_going:
                raise
            out.problems.append(str(exc))
            continue
        out.num_bytes += folder.num_bytes
        out.scenario_ids.append(s.scenario_id)
        out.cities[s.city] += 1
        out.tracks.append(s.num_tracks)
        focal = s.valid[s.focal_index, :width]
        out.focal_steps.append(int(focal.sum()))
        if not focal.all():
            out.focal_gapped += 1
            out.focal_without_now += int(not focal[ARGOVERSE2.now])
        out.lanes.append(amap.num_lanes)
        out.maps_without_centerlines += int(amap.num_lanes_without_centerline > 0)
    out.seconds = time.perf_counter() - start
    out.num_scenes = len(out.scenario_ids)
    return out


def _spread(values: list[int]) -> str:
    if not values:
        return "-"
    a = np.asarray(values)
    return f"min {a.min():.0f} / median {np.median(a):.0f} / max {a.max():.0f}"


def format_av2_split(s: Av2SplitSummary) -> str:
    width = ARGOVERSE2.num_history if s.split == "test" else ARGOVERSE2.num_steps
    rate = s.num_scenes / s.seconds if s.seconds > 0 else 0.0
    complete = s.num_scenes - s.focal_gapped
    lines = [
        f"split {s.split}  (folder {s.location})",
        f"  scenarios            {s.num_scenes}",
        f"  cities               {', '.join(f'{c} {n}' for c, n in sorted(s.cities.items())) or '-'}",
        f"  tracks per scenario  {_spread(s.tracks)}",
        f"  focal track          {complete} complete ({width} steps), {s.focal_gapped} with gaps "
        f"({s.focal_without_now} without step {ARGOVERSE2.now}: future masked, left out of the metrics); "
        f"rows {_spread(s.focal_steps)}",
        f"  map archives         lanes {_spread(s.lanes)}; {s.maps_without_centerlines} with lanes lacking "
        "centerline (av2's computed)",
        f"  bytes                {s.num_bytes / 1e6:.2f} MB, read and checked in {s.seconds:.2f} s "
        f"({rate:.0f} scenarios/s)",
    ]
    if s.problems:
        lines.append(f"  rejected scenarios   {len(s.problems)}")
        lines += [f"    {p}" for p in s.problems]
    return "\n".join(lines)


def _sources(path: Path) -> dict[str, Av2SplitSource]:
    """The splits ``path`` holds: a root, a split folder or plain folder, or one scenario folder."""
    if (path / f"scenario_{path.name}.parquet").is_file():  # one scenario folder
        split = path.parent.name if path.parent.name in SPLITS else ("train" if has_futures(path.parent) else "test")
        source = Av2SplitSource(path.parent, split, plain=True)
        source._by_id = {seq_id_of(path.name): path}
        return {split: source}
    if path.name in SPLITS and is_scenario_folder_set(path):
        return {path.name: Av2SplitSource(path, path.name, plain=True)}
    if is_scenario_folder_set(path) and not (path / "train").is_dir():
        # a plain folder: test without futures, else read with the 110-step checks of train/val
        split = "train" if has_futures(path) else "test"
        return {split: Av2SplitSource(path, split, plain=True)}
    return discover_av2_sources([path])


def inspect_av2_raw(path: Path, *, verify: bool = False, scene: int | None = None, progress: bool = True):
    """Summarise raw Argoverse 2 data at ``path`` (see the module docstring); ``scene``: only the
    scenario whose seq id (the UUID's first 60 bits) that is. Returns a
    :class:`~admbench.datasets.argoverse1.inspect_raw.RawReport`."""
    from admbench.datasets.argoverse1.inspect_raw import RawReport

    path = Path(path)
    if not path.is_dir():
        raise AdmbenchError("no such Argoverse 2 folder", path)
    sources = _sources(path)
    if scene is not None:
        for source in sources.values():
            for ref in source.iter_files({scene}):
                single = Av2SplitSource(Path(ref.name).parent, source.split, plain=True)
                single._by_id = {ref.seq_id: Path(ref.name)}
                return RawReport(format_av2_split(summarise_av2_split(single, progress=False)))
        raise AdmbenchError(f"no scenario with seq id {scene} in {', '.join(sources)}", path)
    summaries = [summarise_av2_split(s, keep_going=verify, progress=progress) for s in sources.values()]
    problems = [p for s in summaries for p in s.problems]
    where: dict[str, str] = {}
    for s in summaries:
        for sid in s.scenario_ids:
            if sid in where:
                problems.append(f"scenario {sid} is in two splits: {where[sid]} and {s.split}")
            where[sid] = s.split
    total = sum(s.num_scenes for s in summaries)
    head = f"{path}: Argoverse 2 raw input, {len(summaries)} split(s), {total} scenarios read and checked"
    tail = [f"problem: {p}" for p in problems if "in two splits" in p]
    return RawReport("\n".join([head, *(format_av2_split(s) for s in summaries), *tail]), problems)
