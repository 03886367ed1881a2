"""HiVT's local frames: RawScene (city frame) -> Scene, with the numbers of HiVT's preprocessing.

This reproduces ``process_argoverse`` / ``get_lane_features`` of HiVT's
``datasets/argoverse_v1_dataset.py`` (facts in ``shared/reference/argoverse1.md`` section 3)
with vectorised numpy instead of a per-actor pandas loop. Readings taken, each checked against
HiVT's code and tested in ``tests/test_frames.py``:

* Arithmetic is float32 as in HiVT, and every rounding step is HiVT's own torch call, so the
  result is HiVT's bit for bit (``tests/test_frames.py`` compares at 0 ulp): city positions are
  cast to float32 *before* the origin is subtracted; ``theta = torch.atan2`` of the float32 AV
  displacement and the rotation matrix from ``torch.cos``/``torch.sin``, all on 0-d tensors as
  HiVT calls them; points go to the scene frame with ``torch.matmul`` (one call for all rows: the
  BLAS kernel gives each row the bits of HiVT's per-actor call, FMA included, which numpy's
  float32 formula would not). numpy's float32 ``arctan2``/``cos``/``sin`` are SIMD
  approximations whose bits differ (``np.arctan2(np.float32(-0.35290527), np.float32(-0.3461914))``
  is -2.346591, HiVT's -2.3465912).
* ``rotate_angles``: HiVT calls ``torch.atan2`` per actor on 0-d tensors, which runs torch's
  scalar kernel (libm's ``atan2f``); torch's vectorised kernel (SLEEF) differs from it in about
  one value in ten. :func:`_atan2_scalar_kernel` runs the scalar kernel over all actors at once.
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
  Query points are the float32 city positions HiVT passes as 0-d tensors, so the official
  ``x - r`` / ``x + r`` of the query square are float32 roundings too (reproduced exactly by
  a per-axis centre and half-width in float64, see :func:`_query_squares`).
* ``lane_actor_index`` pairs (segment, actor) only for the actors with a row at step 19, lane
  major, actors in that same file row order (``product(segments, node_inds_19)``), kept where the
  ``torch.norm`` of ``segment start - actor position at 19`` (HiVT's call on the same [L*K, 2]
  array) is strictly below ``radius``.
* HiVT crashes on a scene with no lane in range (``torch.cat`` of nothing); here such a scene is
  kept with empty lane arrays.

The step numbers above are Argoverse 1's; every one of them comes from the raw scene's
:class:`~admbench.scene.spec.DatasetSpec` (``now`` = ``num_history - 1``: 19 for AV1, 49 for AV2),
so Argoverse 2 scenes (50 observed, 60 future) are framed by the same code: origin at the AV's row
at step 49, heading from its 48 -> 49 displacement, lanes around the actors present at step 49 of
the scenario's own map (:class:`~admbench.maps.argoverse2_map.Av2LogMap`). AV1 results are
unchanged bit for bit (tests/test_frames.py, tests/test_av2_frames.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from admbench.core.paths import printable
from admbench.errors import AdmbenchError
from admbench.scene.contract import RADIUS, Scene
from admbench.scene.limits import MAX_LANE_SEGMENTS, MAX_TRACKS
from admbench.scene.raw import RawScene
from admbench.scene.spec import ARGOVERSE1, DatasetSpec, dataset_spec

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
    """Per actor: index of the last and second-to-last True in ``valid_hist`` [N, H], and count."""
    steps = np.arange(valid_hist.shape[1])
    count = valid_hist.sum(axis=1)
    marked = np.where(valid_hist, steps, -1)
    last = marked.max(axis=1)
    marked2 = np.where(steps[None, :] == last[:, None], -1, marked)
    second = marked2.max(axis=1)
    return np.maximum(last, 0), np.maximum(second, 0), count


def _frame(raw: RawScene, spec: DatasetSpec) -> tuple[np.ndarray, float, torch.Tensor, torch.Tensor]:
    """HiVT's scene frame: float64 origin (the AV's row number ``now``, counting from 0), theta (from
    its row ``now - 1`` to that one, torch float32 as HiVT), float32 origin and rotation matrix."""
    av_steps = np.flatnonzero(raw.valid[raw.av_index])
    now = spec.now
    if av_steps.size < spec.num_history:
        raise AdmbenchError(f"the AV has {av_steps.size} rows; HiVT's frame needs at least "
                            f"{spec.num_history}", raw.source)
    xy = raw.positions[raw.av_index]
    origin64 = xy[av_steps[now]].astype(np.float64)
    o32 = torch.from_numpy(xy[av_steps[now]].astype(_F32))
    heading = o32 - torch.from_numpy(xy[av_steps[now - 1]].astype(_F32))
    theta = torch.atan2(heading[1], heading[0])  # 0-d float32, HiVT's call
    rot = torch.tensor([[torch.cos(theta), -torch.sin(theta)], [torch.sin(theta), torch.cos(theta)]])
    return origin64, float(theta), o32, rot


def to_scene_frame(points: np.ndarray, o32: torch.Tensor, rot: torch.Tensor) -> np.ndarray:
    """float32 city points [..., 2] -> scene frame, ``torch.matmul(p - origin, rot)`` as HiVT computes it."""
    flat = torch.from_numpy(np.ascontiguousarray(points, dtype=_F32).reshape(-1, 2))
    return torch.matmul(flat - o32, rot).numpy().reshape(points.shape)


def _atan2_scalar_kernel(vectors: np.ndarray) -> np.ndarray:
    """``torch.atan2(v[1], v[0])`` per row of float32 ``vectors`` [N, 2], bit-equal to HiVT's 0-d calls.

    torch vectorises a contiguous atan2 with SLEEF, whose float32 bits differ from the scalar
    kernel a 0-d call runs. The columns of an [N, 2] tensor are strided, which torch's elementwise
    loop never vectorises: every element goes through the scalar kernel (tested against 0-d calls)."""
    v = torch.from_numpy(np.ascontiguousarray(vectors, dtype=_F32).reshape(-1, 2))
    return torch.atan2(v[:, 1], v[:, 0]).numpy()


def _query_squares(xy32: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres and per-axis half-widths (float64 [K, 2]) whose float64 ``c - h`` / ``c + h`` are
    exactly the float32 ``x - r`` / ``x + r`` the official box query computes for HiVT's 0-d
    float32 tensors. Both bounds are float32 values, so their sum and difference, and half of
    those, are exact in float64, and so are ``c -/+ h``."""
    lo = (xy32 - _F32(radius)).astype(np.float64)
    hi = (xy32 + _F32(radius)).astype(np.float64)
    return (lo + hi) / 2, (hi - lo) / 2


def _lane_order(lane_ids: np.ndarray, query_index: np.ndarray, lane_row: np.ndarray) -> np.ndarray:
    """Table rows of the lanes in HiVT's order: iteration order of the Python set of lane ids
    built by inserting each query's table-ordered hits, query after query."""
    order = np.lexsort((lane_row, query_index))  # group by query, table order within a query
    rows = lane_row[order]
    ids = lane_ids[rows].tolist()
    id_to_row = dict(zip(ids, rows.tolist()))
    return np.fromiter((id_to_row[i] for i in set(ids)), dtype=np.int64, count=len(id_to_row))


def _lanes(cmap, rows: np.ndarray, o32: torch.Tensor, rot: torch.Tensor):
    """Scene-frame lane segments of the given table rows: starts, vectors, per-segment attributes."""
    ptr = np.asarray(cmap.centerline_ptr, dtype=np.int64)
    starts, ends = ptr[rows], ptr[rows + 1]
    counts = ends - starts
    total = int(counts.sum())
    lane_of_point = np.repeat(np.arange(rows.size), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    point_idx = starts[lane_of_point] + (np.arange(total) - first[lane_of_point])
    local = to_scene_frame(np.asarray(cmap.centerline_points)[point_idx, :2].astype(_F32), o32, rot)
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
    given order), kept where ``torch.norm`` of ``start - actor position`` is strictly < radius.

    The [L * K, 2] differences are taken in torch (its broadcast kernel, not numpy's loop over a
    last axis of 2) and the kept rows gathered by their flat index: the same float32 subtractions
    and the same ``torch.norm`` call, in half the time on real Argoverse 1 scenes (~1,000 segments
    x ~18 actors: 0.38 against 0.67 ms, docs/convert.md)."""
    lanes = torch.from_numpy(np.ascontiguousarray(lane_positions, dtype=_F32))
    here = torch.from_numpy(np.ascontiguousarray(actor_positions, dtype=_F32))
    diff = (lanes[:, None, :] - here[None, :, :]).reshape(-1, 2)  # [L * K, 2], lane major
    kept = torch.nonzero(torch.norm(diff, p=2, dim=-1) < radius, as_tuple=True)[0]
    lane_idx, k = np.divmod(kept.numpy(), max(here.shape[0], 1))
    index = np.stack([lane_idx, actors[k].astype(np.int64)])
    return index, diff.index_select(0, kept).numpy()


def local_frames(positions: np.ndarray, padding_mask: np.ndarray,
                 num_history: int = ARGOVERSE1.num_history) -> tuple[np.ndarray, np.ndarray]:
    """HiVT's rewrite of positions [..., S, 2] into history steps ``x`` [..., H, 2] and future
    offsets ``y`` [..., S - H, 2] from step H - 1 (zero where either end is padded); H =
    ``num_history`` (20 for AV1: S = 50). Bitwise reproducible, so shards store positions only
    and readers call this again."""
    pad = padding_mask
    zero = _F32(0)
    h, now = num_history, num_history - 1
    fut = np.where((pad[..., now:h] | pad[..., h:])[..., None], zero,
                   positions[..., h:, :] - positions[..., now:h, :])
    hist = np.empty(positions.shape[:-2] + (h, 2), dtype=_F32)
    hist[..., 0, :] = 0
    hist[..., 1:, :] = np.where((pad[..., :now] | pad[..., 1:h])[..., None], zero,
                                positions[..., 1:h, :] - positions[..., :now, :])
    return hist, fut.astype(_F32, copy=False)


def build_scene(raw: RawScene, city_map, split: str, radius: float = RADIUS) -> Scene:
    """Frame one raw scene as HiVT's ``process_argoverse`` does (see the module docstring), on the
    time axis of ``raw.dataset``'s spec.

    ``city_map`` is the map of ``raw.city`` (or a container indexable by city; for AV2 the
    scenario's own :class:`~admbench.maps.argoverse2_map.Av2LogMap`) exposing
    ``lane_rows_in_boxes(xy, radius) -> (query_index, lane_row)``, ``centerline_ptr``,
    ``centerline_points``, ``lane_ids``, ``is_intersections``, ``turn_directions``,
    ``traffic_controls``.
    """
    spec = dataset_spec(raw.dataset)
    hist, steps, now = spec.num_history, spec.num_steps, spec.now
    n = int(raw.num_observed)
    t = len(raw.timestamps)
    if t not in (hist, steps):
        raise AdmbenchError(f"{t} unique timestamps; a {spec.name} scene has {steps} "
                            f"({hist} for the test split)", raw.source)
    if not (0 <= raw.av_index < n and 0 <= raw.agent_index < n):
        raise AdmbenchError(f"the AV or the scored agent has no row in the first {hist} timestamps", raw.source)
    if n > MAX_TRACKS:
        raise AdmbenchError(f"{n} actors, more than a scene holds ({MAX_TRACKS})", raw.source)
    valid = np.ascontiguousarray(raw.valid[:n, :steps])
    city_xy = np.ascontiguousarray(raw.positions[:n, :steps], dtype=np.float64)
    t = valid.shape[1]
    origin64, theta, o32, rot = _frame(raw, spec)

    # positions: scene frame wherever a row exists (HiVT's x before the rewrite, cloned)
    local = to_scene_frame(city_xy.astype(_F32), o32, rot)
    positions = np.zeros((n, steps, 2), dtype=_F32)
    positions[:, :t] = np.where(valid[..., None], local, _F32(0))
    padding = np.ones((n, steps), dtype=bool)
    padding[:, :t] = ~valid

    last, second, count = _last_two_valid(valid[:, :hist])
    ar = np.arange(n)
    heading = positions[ar, last] - positions[ar, second]
    rotate_angles = np.where(count > 1, _atan2_scalar_kernel(heading), _F32(0)).astype(_F32)
    padding[padding[:, now] | (count < 2), hist:] = True

    bos = np.zeros((n, hist), dtype=bool)
    bos[:, 0] = ~padding[:, 0]
    bos[:, 1:] = padding[:, :now] & ~padding[:, 1:hist]
    x, y = local_frames(positions, padding, hist)

    # lanes around the actors with a row at step now, queried in CSV row order (AV1)
    if raw.rows_at_now is not None:
        rows_now = np.asarray(raw.rows_at_now, dtype=np.int64)
    else:
        rows_now = np.flatnonzero(valid[:, now]).astype(np.int64)
    cmap = _city_map_for(city_map, raw.city)
    centre, half = _query_squares(city_xy[rows_now, now].astype(_F32), radius)
    q_idx, l_row = cmap.lane_rows_in_boxes(centre, half)
    q_idx, l_row = np.asarray(q_idx, dtype=np.int64), np.asarray(l_row, dtype=np.int64)
    if l_row.size:
        lane_rows = _lane_order(np.asarray(cmap.lane_ids), q_idx, l_row)
        lane_positions, lane_vectors, (inter, turn, traffic) = _lanes(cmap, lane_rows, o32, rot)
    else:
        lane_positions = np.zeros((0, 2), dtype=_F32)
        lane_vectors = np.zeros((0, 2), dtype=_F32)
        inter, turn, traffic = np.zeros(0, bool), np.zeros(0, np.int8), np.zeros(0, bool)
    if len(lane_positions) > MAX_LANE_SEGMENTS:  # before the lane-actor pairs, which grow as L x N
        raise AdmbenchError(f"{len(lane_positions)} lane segments within {radius:g} m of the actors, more than a "
                            f"scene holds ({MAX_LANE_SEGMENTS})", raw.source)
    la_index, la_vectors = lane_actor_pairs(lane_positions, positions[rows_now, now], rows_now, radius)

    return Scene(
        seq_id=int(raw.seq_id),
        city=raw.city,
        split=split,
        source=printable(raw.source),
        timestamps=np.asarray(raw.timestamps[:steps], dtype=np.float64),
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
        y=None if split == "test" else np.ascontiguousarray(y[:, :spec.num_future]),
        lane_positions=lane_positions,
        lane_vectors=lane_vectors,
        is_intersections=inter,
        turn_directions=turn,
        traffic_controls=traffic,
        lane_actor_index=la_index,
        lane_actor_vectors=np.ascontiguousarray(la_vectors, dtype=_F32),
        rows_at_now=rows_now,
        dataset=spec.name,
        categories=None if raw.categories is None else np.asarray(raw.categories[:n], dtype=np.int8),
        scenario_id=raw.scenario_id,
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
        rows_at_now=None if scene.rows_at_now is None else scene.rows_at_now.copy(),
        dataset=scene.dataset,
        categories=None if scene.categories is None else scene.categories.copy(),
        scenario_id=scene.scenario_id,
    )


def perturb_history(raw: RawScene, std: float, rng: np.random.Generator) -> RawScene:
    """A copy of ``raw`` with N(0, std^2) noise (metres, per coordinate) on every valid city position
    of the observed steps (20 for AV1); the future, the validity mask and the map are untouched."""
    h = dataset_spec(raw.dataset).num_history
    positions = raw.positions.copy()
    hist = positions[:, :h]
    mask = raw.valid[:, :h]
    noise = rng.normal(0.0, std, size=hist.shape)
    hist += np.where(mask[..., None], noise, 0.0)
    return dataclasses.replace(raw, positions=positions)  # everything else is shared, unchanged
