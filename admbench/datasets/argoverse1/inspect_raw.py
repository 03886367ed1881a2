"""What ``admbench inspect`` says about raw Argoverse 1 inputs: one CSV, a split, an archive, a root.

Every number comes from :func:`~admbench.datasets.argoverse1.csv_reader.read_scenario`, so inspecting an
input also validates every scene in it exactly as the converter will: without ``--verify`` the
first bad scene stops the run (one line, exit 2); with ``--verify`` every scene is read, the
summary is printed, and then each bad scene is listed before exiting 2.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from admbench.datasets.argoverse1.csv_reader import read_scenario
from admbench.datasets.argoverse1.sources import (
    SHARD_SPLIT_NAMES,
    ArchiveSource,
    FolderSource,
    SplitSource,
    discover_sources,
)
from admbench.errors import AdmbenchError
from admbench.scene import NUM_HISTORY, OBJECT_TYPES
from admbench.scene.raw import RawScene


@dataclass
class SceneSummary:
    """One scenario at a glance."""

    seq_id: int
    name: str
    split: str | None  # shard split name, None when the file's folder does not say
    city: str
    num_tracks: int
    num_observed: int
    num_rows: int
    num_timestamps: int
    span_s: float
    largest_gap_s: float
    agent_id: str
    av_id: str
    counts_by_type: dict[str, int]


def summarise_scene(raw: RawScene, split: str | None = None) -> SceneSummary:
    gaps = np.diff(raw.timestamps)
    types = Counter(OBJECT_TYPES[i] for i in raw.object_types.tolist())
    return SceneSummary(
        seq_id=raw.seq_id,
        name=raw.source,
        split=split,
        city=raw.city,
        num_tracks=len(raw.track_ids),
        num_observed=raw.num_observed,
        num_rows=int(raw.valid.sum()),
        num_timestamps=int(raw.timestamps.size),
        span_s=float(raw.timestamps[-1] - raw.timestamps[0]),
        largest_gap_s=float(gaps.max()) if gaps.size else 0.0,
        agent_id=raw.track_ids[raw.agent_index],
        av_id=raw.track_ids[raw.av_index],
        counts_by_type={t: types.get(t, 0) for t in OBJECT_TYPES},
    )


def format_scene(s: SceneSummary) -> str:
    split = s.split or "unknown (folder is not a split folder; 20 to 50 timestamps accepted)"
    future_only = s.num_tracks - s.num_observed
    return "\n".join([
        f"{s.name}: scene {s.seq_id}, split {split}",
        f"  city                 {s.city}",
        f"  tracks               {s.num_tracks} ({s.num_observed} seen in the first {NUM_HISTORY} steps, "
        f"{future_only} only later); " + ", ".join(f"{k} {v}" for k, v in s.counts_by_type.items()),
        f"  rows                 {s.num_rows}",
        f"  timestamps           {s.num_timestamps}, span {s.span_s:.2f} s, largest gap {s.largest_gap_s:.2f} s",
        f"  AGENT                {s.agent_id}",
        f"  AV                   {s.av_id}",
    ])


@dataclass
class SplitSummary:
    """A split's scenes in aggregate (and, with keep_going, the scenes that failed)."""

    split: str  # folder name
    shard_split: str
    location: str
    kind: str  # "archive" | "folder"
    num_scenes: int = 0
    seq_id_range: tuple[int, int] | None = None
    cities: Counter[str] = field(default_factory=Counter)
    tracks: list[int] = field(default_factory=list)
    observed: list[int] = field(default_factory=list)
    timestamps: Counter[int] = field(default_factory=Counter)
    spans: list[float] = field(default_factory=list)
    num_bytes: int = 0
    seconds: float = 0.0
    problems: list[str] = field(default_factory=list)


def summarise_split(source: SplitSource, *, keep_going: bool = False, progress: bool = True) -> SplitSummary:
    """Read every scene of ``source`` with the CSV reader and aggregate; raise on the first bad one
    unless ``keep_going``, which collects each problem instead."""
    kind = "archive" if isinstance(source, ArchiveSource) else "folder"
    out = SplitSummary(source.split, source.shard_split, str(source.location), kind)
    total = len(source.seq_ids()) if isinstance(source, FolderSource) else None
    ids: list[int] = []
    start = time.perf_counter()
    files = tqdm(source.iter_files(), total=total, desc=f"reading {source.split}", unit=" scenes",
                 disable=None if progress else True, file=sys.stderr, leave=False)
    for f in files:
        out.num_bytes += len(f.data)
        try:
            raw = read_scenario(f.data, name=f.name, split=source.shard_split, seq_id=f.seq_id)
        except AdmbenchError as exc:
            if not keep_going:
                raise
            out.problems.append(str(exc))
            continue
        ids.append(raw.seq_id)
        out.cities[raw.city] += 1
        out.tracks.append(len(raw.track_ids))
        out.observed.append(raw.num_observed)
        out.timestamps[int(raw.timestamps.size)] += 1
        out.spans.append(float(raw.timestamps[-1] - raw.timestamps[0]))
    out.seconds = time.perf_counter() - start
    out.num_scenes = len(ids)
    if ids:
        out.seq_id_range = (min(ids), max(ids))
    return out


def _spread(values: list[int] | list[float], fmt: str = "{:.0f}") -> str:
    if not values:
        return "-"
    a = np.asarray(values)
    return " / ".join(f"{k} {fmt.format(v)}" for k, v in
                      (("min", a.min()), ("median", np.median(a)), ("max", a.max())))


def format_split(s: SplitSummary) -> str:
    where = Path(s.location)
    place = where.name if s.kind == "archive" else f"{where.parent.name}/{where.name}"
    steps = ", ".join(f"{t}: {n}" for t, n in sorted(s.timestamps.items())) or "-"
    if len(s.timestamps) == 1:
        steps = f"{next(iter(s.timestamps))} (every scene)"
    rate = s.num_scenes / s.seconds if s.seconds > 0 else 0.0
    ids = f" (seq ids {s.seq_id_range[0]} .. {s.seq_id_range[1]})" if s.seq_id_range else ""
    lines = [
        f"split {s.split} -> shard split {s.shard_split}  ({s.kind} {place})",
        f"  scenes               {s.num_scenes}{ids}",
        f"  cities               {', '.join(f'{c} {n}' for c, n in sorted(s.cities.items())) or '-'}",
        f"  tracks per scene     {_spread(s.tracks)}",
        f"  observed per scene   {_spread(s.observed)}  (tracks with a row in the first {NUM_HISTORY} steps)",
        f"  timestamps per scene {steps}",
        f"  span per scene (s)   {_spread(s.spans, '{:.2f}')}",
        f"  CSV bytes            {s.num_bytes / 1e6:.2f} MB, read and checked in {s.seconds:.2f} s "
        f"({rate:.0f} scenes/s)",
    ]
    if s.problems:
        lines.append(f"  rejected scenes      {len(s.problems)}")
        lines += [f"    {p}" for p in s.problems]
    return "\n".join(lines)


@dataclass
class RawReport:
    """The text to print, and the problems (bad scenes) that make the command exit 2."""

    text: str
    problems: list[str] = field(default_factory=list)

    def raise_if_problems(self) -> None:
        if self.problems:
            raise AdmbenchError(f"{len(self.problems)} scene(s) rejected; first: {self.problems[0]}")


def _split_of_csv(path: Path) -> str | None:
    """The shard split a CSV's folder names (``<split>/data/<id>.csv``), if it does."""
    if path.parent.name == "data" and path.parent.parent.name in SHARD_SPLIT_NAMES:
        return SHARD_SPLIT_NAMES[path.parent.parent.name]
    return None


def inspect_csv(path: Path, scene: int | None = None) -> str:
    split = _split_of_csv(path)
    raw = read_scenario(path, split=split)
    if scene is not None and scene != raw.seq_id:
        raise AdmbenchError(f"--scene {scene} does not match this file's seq id {raw.seq_id}", path)
    return format_scene(summarise_scene(raw, split))


def inspect_raw(path: Path, *, verify: bool = False, scene: int | None = None, progress: bool = True) -> RawReport:
    """Summarise a CSV, a split folder, an archive or an Argoverse root (see the module docstring).

    ``scene``: describe only that scenario (in every split that holds it) instead of aggregating.
    """
    path = Path(path)
    if not path.exists():
        raise AdmbenchError("no such file or directory", path)
    if path.is_file() and path.suffix == ".csv":
        return RawReport(inspect_csv(path, scene))
    sources = discover_sources([path], None)
    if scene is not None:
        found = []
        for source in sources.values():
            for f in source.iter_files({scene}):
                raw = read_scenario(f.data, name=f.name, split=source.shard_split, seq_id=f.seq_id)
                found.append(format_scene(summarise_scene(raw, source.shard_split)))
        if not found:
            raise AdmbenchError(f"no scenario {scene} in {', '.join(sources)}", path)
        return RawReport("\n".join(found))
    summaries = [summarise_split(s, keep_going=verify, progress=progress) for s in sources.values()]
    total = sum(s.num_scenes for s in summaries)
    head = f"{path}: Argoverse 1 raw input, {len(summaries)} split(s), {total} scenes read and checked"
    problems = [p for s in summaries for p in s.problems]
    return RawReport("\n".join([head, *(format_split(s) for s in summaries)]), problems)
