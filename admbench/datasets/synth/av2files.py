"""Write a :class:`SceneBatch` as Argoverse 2 scenario folders: ``scenario_<id>.parquet`` + map.

The same simulated city as the Argoverse 1 files (:mod:`.network`, :mod:`.traffic`), on AV2's
time axis: 110 steps at exactly 10 Hz with the present at step 49 (AV2 stores time as a start,
an end and a count, so the timestamps are uniform), 50 rows per track in the test split. Columns,
types and values follow the official format (:data:`admbench.datasets.argoverse2.scenario.COLUMNS`):

* track ids are the decimal track numbers, the ego vehicle is ``AV``; every synthetic actor is a
  ``vehicle`` (the city has cars only);
* with ``focal_gaps`` (``admbench synth --format av2 --focal-gaps F``), about F of the scenes'
  focal tracks miss steps at the end or in the middle (:func:`gap_focal_tracks`);
* categories: the AGENT is the focal track (3); OTHERS present at all 110 steps are scored (2),
  the AV and OTHERS with at least 30 steps are unscored (1), the rest are fragments (0);
* heading is the route's tangent at the actor's place (the direction of its lane), velocity the
  central difference of the noise-free track over the 0.1 s steps.

The map archive holds the lane segments whose box comes within :data:`MAP_MARGIN` of the AV's
drive (as the real archives hold the lanes around the log; 50 m gives archives of about the
real files' size, ~100 KB): the synthetic centerline (rounded to
cm, as the real files are), boundaries 1.75 m to either side, mark types from the neighbours
(dashed white between lanes of one direction, double yellow at the road's centre, solid white at
the kerb, none inside junctions), neighbours, predecessors and successors (which may name lanes
outside the archive, as real ones do), ``is_intersection`` and lane type ``VEHICLE``; one drivable
area (the box around those lanes: the synthetic city has no kerb model) and no pedestrian
crossings (it has no pedestrians). Each lane's JSON text is built once per city and joined per
scene, so no Python loop touches a point on the per-scene path.
"""

from __future__ import annotations

import json
import os
import uuid
from functools import lru_cache
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from admbench.core.atomic import injected_fault
from admbench.datasets.argoverse2.scenario import COLUMNS
from admbench.datasets.synth.network import LANE_WIDTH, RoadNetwork, build_network
from admbench.datasets.synth.routes import DS, RouteLibrary
from admbench.datasets.synth.traffic import AGENT, AV, SceneBatch
from admbench.maps.argoverse2_archive import map_archive_name
from admbench.scene.spec import ARGOVERSE2

CITY_NAMES = {"PIT": "pittsburgh", "MIA": "miami"}
MAP_MARGIN = 50  # m (L-inf) around the box of the AV's positions: archives of about the real files' size
FOCAL, SCORED, UNSCORED, FRAGMENT = 3, 2, 1, 0
UNSCORED_MIN_STEPS = 30
_SCHEMA = pa.schema([pa.field(name, t) for name, t in COLUMNS.items()])


def scenario_ids(rng: np.random.Generator, n: int) -> list[str]:
    """``n`` random version-4 UUID strings drawn from ``rng`` (deterministic in its seed)."""
    raw = rng.integers(0, 256, size=(n, 16), dtype=np.uint8)
    return [str(uuid.UUID(bytes=bytes(r), version=4)) for r in raw]


def _points(xy: np.ndarray) -> str:
    return "[" + ", ".join(f'{{"x": {x:.2f}, "y": {y:.2f}, "z": 0.0}}' for x, y in xy.tolist()) + "]"


@lru_cache(maxsize=4)
def _lane_json(city: str) -> tuple[list[str], np.ndarray]:
    """Each lane's ``"<id>": {...}`` JSON text, and lane boxes [L, 4] over both boundaries."""
    net: RoadNetwork = build_network(city)
    cl = np.round(net.centerlines, 2)
    tangent = np.gradient(net.centerlines, axis=1)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-9)
    left_normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
    left = net.centerlines + 0.5 * LANE_WIDTH * left_normal
    right = net.centerlines - 0.5 * LANE_WIDTH * left_normal
    ids = net.lane_ids.tolist()
    texts = []
    for i, lane_id in enumerate(ids):
        ln, rn = int(net.l_neighbor[i]), int(net.r_neighbor[i])
        inside = bool(net.is_intersection[i])
        left_mark = "NONE" if inside else ("DASHED_WHITE" if ln >= 0 else "DOUBLE_SOLID_YELLOW")
        right_mark = "NONE" if inside else ("DASHED_WHITE" if rn >= 0 else "SOLID_WHITE")
        lane = (
            f'"centerline": {_points(cl[i])}, "id": {lane_id}, "is_intersection": {json.dumps(inside)}, '
            f'"lane_type": "VEHICLE", "left_lane_boundary": {_points(left[i])}, '
            f'"left_lane_mark_type": "{left_mark}", "left_neighbor_id": {json.dumps(ids[ln] if ln >= 0 else None)}, '
            f'"predecessors": {json.dumps([ids[j] for j in net.predecessors[i]])}, '
            f'"right_lane_boundary": {_points(right[i])}, "right_lane_mark_type": "{right_mark}", '
            f'"right_neighbor_id": {json.dumps(ids[rn] if rn >= 0 else None)}, '
            f'"successors": {json.dumps([ids[j] for j in net.successors[i]])}'
        )
        texts.append(f'"{lane_id}": {{{lane}}}')
    both = np.concatenate([left, right], axis=1)
    boxes = np.concatenate([both.min(axis=1), both.max(axis=1)], axis=1)
    return texts, boxes


def _map_text(city: str, rows: np.ndarray, area_id: int) -> str:
    texts, boxes = _lane_json(city)
    lo, hi = boxes[rows, :2].min(axis=0), boxes[rows, 2:].max(axis=0)
    ring = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    area = f'"{area_id}": {{"area_boundary": {_points(ring)}, "id": {area_id}}}'
    lanes = ", ".join(texts[r] for r in rows.tolist())
    return f'{{"drivable_areas": {{{area}}}, "lane_segments": {{{lanes}}}, "pedestrian_crossings": {{}}}}'


def _map_rows(city: str, batch: SceneBatch) -> list[np.ndarray]:
    """Per scene: the lanes whose box is within MAP_MARGIN (L-inf) of the AV's box over the scene."""
    _, boxes = _lane_json(city)
    av = np.flatnonzero(batch.kind == AV)
    av_xy = batch.clean[av]  # [B, T, 2], one AV per scene in scene order
    lo, hi = av_xy.min(axis=1) - MAP_MARGIN, av_xy.max(axis=1) + MAP_MARGIN
    near = ((boxes[None, :, 0] <= hi[:, None, 0]) & (boxes[None, :, 2] >= lo[:, None, 0])
            & (boxes[None, :, 1] <= hi[:, None, 1]) & (boxes[None, :, 3] >= lo[:, None, 1]))
    return [np.flatnonzero(row) for row in near]


def _categories(batch: SceneBatch) -> np.ndarray:
    """Track category per actor, from its whole simulated track (the test split keeps them too)."""
    count = batch.valid.sum(axis=1)
    cat = np.where(count >= batch.valid.shape[1], SCORED, np.where(count >= UNSCORED_MIN_STEPS, UNSCORED, FRAGMENT))
    cat[batch.kind == AV] = UNSCORED
    cat[batch.kind == AGENT] = FOCAL
    return cat.astype(np.int64)


def scenario_table(batch: SceneBatch, lib: RouteLibrary, ids: list[str], steps: int) -> tuple[pa.Table, np.ndarray]:
    """All scenes' rows as one table in the official column order (scene, then track, then time),
    and the row offset of each scene [B + 1]."""
    actor, t = np.nonzero(batch.valid[:, :steps])  # actor-major: grouped by scene, then track, then time
    scene = batch.scene[actor]
    track_text = np.where(batch.kind == AV, "AV", batch.track_num.astype("U12"))
    agent_text = track_text[batch.agent]
    ts_ns = batch.timestamps * 1e9
    here = lib.position(batch.route[actor], batch.arc[actor, t])
    ahead = lib.position(batch.route[actor], batch.arc[actor, t] + DS)
    heading = np.arctan2(ahead[:, 1] - here[:, 1], ahead[:, 0] - here[:, 0])
    velocity = np.gradient(batch.clean, 0.1, axis=1)[actor, t]
    city = CITY_NAMES[batch.city]
    scene_ids = np.array(ids)
    num_ts = ARGOVERSE2.num_steps
    columns = {
        "observed": pa.array(t < ARGOVERSE2.num_history),
        "track_id": pa.array(track_text[actor]),
        "object_type": pa.array(np.full(len(actor), "vehicle")),
        "object_category": pa.array(_categories(batch)[actor]),
        "timestep": pa.array(t.astype(np.int64)),
        "position_x": pa.array(batch.positions[actor, t, 0]),
        "position_y": pa.array(batch.positions[actor, t, 1]),
        "heading": pa.array(heading),
        "velocity_x": pa.array(velocity[:, 0]),
        "velocity_y": pa.array(velocity[:, 1]),
        "scenario_id": pa.array(scene_ids[scene]),
        "start_timestamp": pa.array(ts_ns[scene, 0]),
        "end_timestamp": pa.array(ts_ns[scene, num_ts - 1]),
        "num_timestamps": pa.array(np.full(len(actor), num_ts, dtype=np.int64)),
        "focal_track_id": pa.array(agent_text[scene]),
        "city": pa.array(np.full(len(actor), city)),
    }
    table = pa.Table.from_arrays([columns[name] for name in _SCHEMA.names], schema=_SCHEMA)
    offsets = np.concatenate([[0], np.cumsum(np.bincount(scene, minlength=batch.num_scenes))])
    return table, offsets


GAP_END_MAX = 10  # a gapped focal track misses its last 1..10 steps ...
GAP_RUN_MAX = 6  # ... or a run of 1..6 steps inside the scenario, clear of the last observed step


def gap_focal_tracks(batch: SceneBatch, rng: np.random.Generator, fraction: float) -> int:
    """Remove steps from the focal track of about ``fraction`` of the scenes (in place, on
    ``batch.valid``), as real AV2 train/val files sometimes have (github.com/argoverse/av2-api/issues/47 and /209): half
    of them lose their last steps, half a run in the middle; the last observed step (49) always
    stays, so every such scenario converts and scores (docs/readers.md). Returns how many scenes
    were gapped. ``fraction`` 0 draws nothing, so the files are those of a run without gaps."""
    if fraction <= 0:
        return 0
    b = batch.num_scenes
    chosen = np.flatnonzero(rng.random(b) < fraction)
    steps = batch.valid.shape[1]
    now = ARGOVERSE2.now
    at_end = rng.random(len(chosen)) < 0.5
    length = np.where(at_end, rng.integers(1, GAP_END_MAX + 1, len(chosen)),
                      rng.integers(1, GAP_RUN_MAX + 1, len(chosen)))
    # a middle run starts in [1, now - run) or (now, steps - run - 1): never at step 0's only row,
    # never on the last observed step, never the track's end
    late = rng.random(len(chosen)) < 0.5
    start_early = rng.integers(1, np.maximum(now - length, 2))
    start_late = rng.integers(now + 1, steps - length - 1)
    start = np.where(at_end, steps - length, np.where(late, start_late, start_early))
    t = np.arange(steps)
    drop = (t[None] >= start[:, None]) & (t[None] < (start + length)[:, None])
    drop[:, now] = False
    batch.valid[batch.agent[chosen]] &= ~drop
    return int(len(chosen))


def write_av2_batch(folder: Path, batch: SceneBatch, lib: RouteLibrary, ids: list[str], steps: int,
                    area_base: int) -> int:
    """Write one folder ``<folder>/<id>/`` per scene of ``batch``; returns the bytes written."""
    table, offsets = scenario_table(batch, lib, ids, steps)
    rows = _map_rows(batch.city, batch)
    total = 0
    for i, sid in enumerate(ids):
        scene_dir = folder / sid
        scene_dir.mkdir(parents=True, exist_ok=True)
        path = scene_dir / f"scenario_{sid}.parquet"
        injected_fault(path)
        pq.write_table(table.slice(int(offsets[i]), int(offsets[i + 1] - offsets[i])), path, compression="snappy")
        text = _map_text(batch.city, rows[i], area_base + i).encode()
        fd = os.open(scene_dir / map_archive_name(sid), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            total += os.write(fd, text)
        finally:
            os.close(fd)
        total += path.stat().st_size
    return total
