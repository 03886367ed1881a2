"""HiVT's local frames: RawScene (city frame) -> Scene, with the numbers of HiVT's preprocessing.

This reproduces ``process_argoverse`` / ``get_lane_features`` of HiVT's
``datasets/argoverse_v1_dataset.py`` (facts in ``shared/reference/argoverse1.md`` section 3)
with vectorised numpy instead of a per-actor pandas loop. Readings taken, each checked against
HiVT's code and tested in ``tests/test_frames.py``:

* Arithmetic is float32 as in HiVT: city positions are cast to float32 *before* the origin is
  subtracted (HiVT builds float tensors from the CSV values), ``theta = atan2`` of the float32
  AV displacement, and the rotation matrix is built from float32 cos/sin.
* The origin is HiVT's ``av_df[19]``: the AV's 20th row (its step 19 whenever the AV has all
  rows, as in every real file); the heading uses its 19th row. ``Scene.origin`` stores that
  city position in float64, ``Scene.theta`` the float32 angle.
* ``positions`` holds the scene-frame position wherever a CSV row exists -- also in the future of
  actors whose future HiVT masks (absent at step 19, or fewer than two observed steps): HiVT
  clones ``x`` before rewriting it and never zeroes those entries. ``x``/``y`` are zero there.
* ``rotate_angles`` is the heading of the last two *valid* historical positions (not
  necessarily adjacent); 0 with fewer than two.
* Lanes: HiVT queries ``get_lane_ids_in_xy_bbox`` around each CSV row at step 19 in file row
  order, ``update``-s one Python ``set`` with each table-ordered id list and iterates the set.
  That order is CPython's set order for that insertion sequence, so it is reproduced by building
  the same small set (one ``set()`` over the concatenated ids inserts them in the same order as
  successive ``update`` calls) -- a per-scene operation on a few hundred ints, not a row loop.
  Query points are the float32-rounded city positions HiVT passes.
* ``lane_actor_index`` pairs (segment, actor) only for the actors with a row at step 19, lane
  major, actors in that same file row order (``product(segments, node_inds_19)``), kept where the
  float32 norm of ``segment start - actor position at 19`` is strictly below ``radius``.
* HiVT crashes on a scene with no lane in range (``torch.cat`` of nothing); here such a scene is
  kept with empty lane arrays.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from admbench.errors import AdmbenchError
from admbench.scene.contract import NUM_FUTURE, NUM_HISTORY, NUM_STEPS, RADIUS, Scene
from admbench.scene.raw import RawScene

_F32 = np.float32


def _city_map_for(city_map, city: str):
    """Accept a per-city map (has ``lane_rows_in_boxes``) or a container of them keyed by city."""
    if hasattr(city_map, "lane_rows_in_boxes"):
        return city_map
    for getter in ("city", "get_city", "__getitem__"):
        if hasattr(city_map, getter):
            return getattr(city_map, getter)(city)
    raise TypeError(f"{type(city_map).__name__} is not a city map (no lane_rows_in_boxes)")


def _last_two_valid(valid_hist: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per actor: index of the last and second-to-last True in ``valid_hist`` [N, 20], and count."""
    steps = np.arange(valid_hist.shape[1])
    count = valid_hist.sum(axis=1)
    marked = np.where(valid_hist, steps, -1)
    last = marked.max(axis=1)
    marked2 = np.where(steps[None, :] == last[:, None], -1, marked)
    second = marked2.max(axis=1)
    return np.maximum(last, 0), np.maximum(second, 0), count


def _frame(raw: RawScene) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """HiVT's scene frame: float32 origin (AV's 20th row), theta (19th -> 20th), rotation matrix."""
    av_steps = np.flatnonzero(raw.valid[raw.av_index])
    if av_steps.size < NUM_HISTORY:
        raise AdmbenchError(f"the AV has {av_steps.size} rows; HiVT's frame needs at least 20", raw.source)
    xy = raw.positions[raw.av_index]
    origin64 = xy[av_steps[19]].astype(np.float64)
    o32 = xy[av_steps[19]].astype(_F32)
    heading = o32 - xy[av_steps[18]].astype(_F32)
    theta = np.arctan2(heading[1], heading[0])  # float32
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -s], [s, c]], dtype=_F32)
    return origin64, float(theta), o32, rot


def _lane_order(lane_ids: np.ndarray, query_index: np.ndarray, lane_row: np.ndarray) -> np.ndarray:
    """Table rows of the lanes in HiVT's order: iteration order of the Python set of lane ids
    built by inserting each query's table-ordered hits, query after query."""
    order = np.lexsort((lane_row, query_index))  # group by query, table order within a query
    rows = lane_row[order]
    ids = lane_ids[rows].tolist()
    id_to_row = dict(zip(ids, rows.tolist()))
    return np.fromiter((id_to_row[i] for i in set(ids)), dtype=np.int64, count=len(id_to_row))


def _lanes(cmap, rows: np.ndarray, o32: np.ndarray, rot: np.ndarray):
    """Scene-frame lane segments of the given table rows: starts, vectors, per-segment attributes."""
    ptr = np.asarray(cmap.centerline_ptr, dtype=np.int64)
    starts, ends = ptr[rows], ptr[rows + 1]
    counts = ends - starts
    total = int(counts.sum())
    lane_of_point = np.repeat(np.arange(rows.size), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    point_idx = starts[lane_of_point] + (np.arange(total) - first[lane_of_point])
    pts = np.asarray(cmap.centerline_points)[point_idx, :2].astype(_F32)
    local = (pts - o32) @ rot
    is_start = np.ones(total, dtype=bool)
    is_start[np.cumsum(counts)[counts > 0] - 1] = False  # the last point of each lane starts nothing
    seg = np.flatnonzero(is_start)
    lane_positions = local[seg]
    lane_vectors = local[seg + 1] - local[seg]
    seg_lane = lane_of_point[seg]
    src = rows[seg_lane]
    attrs = (
        np.asarray(cmap.is_intersections)[src].astype(bool),
        np.asarray(cmap.turn_directions)[src].astype(np.int8),
        np.asarray(cmap.traffic_controls)[src].astype(bool),
    )
    return lane_positions, lane_vectors, attrs


def lane_actor_pairs(
    lane_positions: np.ndarray, actor_positions: np.ndarray, actors: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """HiVT's (segment, actor) pairs: every segment x every listed actor (lane major, actors in the
    given order), kept where the float32 norm of ``start - actor position`` is strictly < radius."""
    diff = lane_positions[:, None, :] - actor_positions[None, :, :]  # [L, K, 2] float32
    keep = np.sqrt(diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1]) < radius
    lane_idx, k = np.nonzero(keep)
    index = np.stack([lane_idx.astype(np.int64), actors[k].astype(np.int64)])
    return index, diff[lane_idx, k]


def local_frames(positions: np.ndarray, padding_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """HiVT's rewrite of positions [..., 50, 2] into history steps ``x`` [..., 20, 2] and future
    offsets ``y`` [..., 30, 2] (zero where either end is padded). Bitwise reproducible, so shards
    store positions only and readers call this again."""
    pad = padding_mask
    zero = _F32(0)
    fut = np.where((pad[..., 19:20] | pad[..., 20:])[..., None], zero,
                   positions[..., 20:, :] - positions[..., 19:20, :])
    hist = np.empty(positions.shape[:-2] + (NUM_HISTORY, 2), dtype=_F32)
    hist[..., 0, :] = 0
    hist[..., 1:, :] = np.where((pad[..., :19] | pad[..., 1:20])[..., None], zero,
                                positions[..., 1:20, :] - positions[..., :19, :])
    return hist, fut.astype(_F32, copy=False)


def build_scene(raw: RawScene, city_map, split: str, radius: float = RADIUS) -> Scene:
    """Frame one raw scene as HiVT's ``process_argoverse`` does (see the module docstring).

    ``city_map`` is the map of ``raw.city`` (or a container indexable by city) exposing
    ``lane_rows_in_boxes(xy, radius) -> (query_index, lane_row)``, ``centerline_ptr``,
    ``centerline_points``, ``lane_ids``, ``is_intersections``, ``turn_directions``,
    ``traffic_controls``.
    """
    n = int(raw.num_observed)
    t = len(raw.timestamps)
    if t not in (NUM_HISTORY, NUM_STEPS):
        raise AdmbenchError(f"{t} unique timestamps; a scene has 50 (20 for the test split)", raw.source)
    if not (0 <= raw.av_index < n and 0 <= raw.agent_index < n):
        raise AdmbenchError("the AV or the AGENT has no row in the first 20 timestamps", raw.source)
    valid = np.ascontiguousarray(raw.valid[:n, :NUM_STEPS])
    city_xy = np.ascontiguousarray(raw.positions[:n, :NUM_STEPS], dtype=np.float64)
    t = valid.shape[1]
    origin64, theta, o32, rot = _frame(raw)

    # positions: scene frame wherever a row exists (HiVT's x before the rewrite, cloned)
    local = (city_xy.astype(_F32) - o32) @ rot
    positions = np.zeros((n, NUM_STEPS, 2), dtype=_F32)
    positions[:, :t] = np.where(valid[..., None], local, _F32(0))
    padding = np.ones((n, NUM_STEPS), dtype=bool)
    padding[:, :t] = ~valid

    last, second, count = _last_two_valid(valid[:, :NUM_HISTORY])
    ar = np.arange(n)
    heading = positions[ar, last] - positions[ar, second]
    rotate_angles = np.where(count > 1, np.arctan2(heading[:, 1], heading[:, 0]), _F32(0)).astype(_F32)
    padding[padding[:, 19] | (count < 2), NUM_HISTORY:] = True

    bos = np.zeros((n, NUM_HISTORY), dtype=bool)
    bos[:, 0] = ~padding[:, 0]
    bos[:, 1:] = padding[:, :19] & ~padding[:, 1:20]
    x, y = local_frames(positions, padding)

    # lanes around the actors with a row at step 19, queried in CSV row order
    if raw.rows_at_19 is not None:
        rows19 = np.asarray(raw.rows_at_19, dtype=np.int64)
    else:
        rows19 = np.flatnonzero(valid[:, 19]).astype(np.int64)
    cmap = _city_map_for(city_map, raw.city)
    query_xy = city_xy[rows19, 19].astype(_F32).astype(np.float64)
    q_idx, l_row = cmap.lane_rows_in_boxes(query_xy, radius)
    q_idx, l_row = np.asarray(q_idx, dtype=np.int64), np.asarray(l_row, dtype=np.int64)
    if l_row.size:
        lane_rows = _lane_order(np.asarray(cmap.lane_ids), q_idx, l_row)
        lane_positions, lane_vectors, (inter, turn, traffic) = _lanes(cmap, lane_rows, o32, rot)
    else:
        lane_positions = np.zeros((0, 2), dtype=_F32)
        lane_vectors = np.zeros((0, 2), dtype=_F32)
        inter, turn, traffic = np.zeros(0, bool), np.zeros(0, np.int8), np.zeros(0, bool)
    la_index, la_vectors = lane_actor_pairs(lane_positions, positions[rows19, 19], rows19, radius)

    return Scene(
        seq_id=int(raw.seq_id),
        city=raw.city,
        split=split,
        source=raw.source,
        timestamps=np.asarray(raw.timestamps[:NUM_STEPS], dtype=np.float64),
        track_ids=list(raw.track_ids[:n]),
        object_types=np.asarray(raw.object_types[:n], dtype=np.int8),
        av_index=int(raw.av_index),
        agent_index=int(raw.agent_index),
        city_positions=np.where(valid[..., None], city_xy, 0.0),
        valid=valid,
        origin=origin64,
        theta=theta,
        positions=positions,
        padding_mask=padding,
        bos_mask=bos,
        rotate_angles=rotate_angles,
        x=x,
        y=None if split == "test" else np.ascontiguousarray(y[:, :NUM_FUTURE]),
        lane_positions=lane_positions,
        lane_vectors=lane_vectors,
        is_intersections=inter,
        turn_directions=turn,
        traffic_controls=traffic,
        lane_actor_index=la_index,
        lane_actor_vectors=np.ascontiguousarray(la_vectors, dtype=_F32),
        rows_at_19=rows19,
    )


def raw_from_scene(scene: Scene) -> RawScene:
    """The RawScene a Scene was framed from (observed actors only; future-only actors were dropped,
    which does not change the framing). ``build_scene(raw_from_scene(s), map, s.split)`` gives s."""
    return RawScene(
        seq_id=scene.seq_id,
        city=scene.city,
        source=scene.source,
        timestamps=scene.timestamps.copy(),
        track_ids=list(scene.track_ids),
        object_types=scene.object_types.copy(),
        positions=scene.city_positions.copy(),
        valid=scene.valid.copy(),
        av_index=scene.av_index,
        agent_index=scene.agent_index,
        num_observed=scene.num_actors,
        rows_at_19=None if scene.rows_at_19 is None else scene.rows_at_19.copy(),
    )


def perturb_history(raw: RawScene, std: float, rng: np.random.Generator) -> RawScene:
    """A copy of ``raw`` with N(0, std^2) noise (metres, per coordinate) on every valid city position
    of the first 20 steps; the future, the validity mask and the map are untouched."""
    positions = raw.positions.copy()
    hist = positions[:, :NUM_HISTORY]
    mask = raw.valid[:, :NUM_HISTORY]
    noise = rng.normal(0.0, std, size=hist.shape)
    hist += np.where(mask[..., None], noise, 0.0)
    return dataclasses.replace(raw, positions=positions)  # everything else is shared, unchanged
