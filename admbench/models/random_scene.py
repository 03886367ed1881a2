"""Random but internally consistent Scene objects for the model tests and ``admbench bench inference``.

Lives in the package (not tests/) because the latency benchmark needs a median-size scene when no
shards are given; it is never used for training or evaluation.

Tracks are smooth random drives (constant acceleration + heading drift) in a ~150 m square, some
actors appear late or vanish early, and HiVT's preprocessing rules are applied to them (scene frame
at the AV, padding/bos masks, step displacements, future offsets, rotate_angles from the last two
valid observed positions, lane-actor pairs under 50 m), so a model sees what a converted shard holds.
"""

from __future__ import annotations

import numpy as np

from admbench.scene.contract import RADIUS, Scene


def random_scene(rng: np.random.Generator, num_actors: int = 12, num_lanes: int = 80, seq_id: int = 0,
                 extent: float = 75.0, with_future: bool = True, radius: float = RADIUS) -> Scene:
    n, steps = num_actors, 50
    start = rng.uniform(-extent, extent, size=(n, 2))
    heading = rng.uniform(-np.pi, np.pi, size=n) + np.cumsum(rng.normal(0, 0.01, size=(n, steps)), 1).T
    speed = np.clip(rng.uniform(0, 15, size=n)[None] + np.cumsum(rng.normal(0, 0.1, (steps, n)), 0), 0, None)
    step = np.stack([np.cos(heading), np.sin(heading)], -1) * speed[..., None] * 0.1  # [50, N, 2]
    city = (start[None] + np.cumsum(step, 0)).transpose(1, 0, 2)  # [N, 50, 2]
    valid = np.ones((n, steps), dtype=bool)
    # late arrivals and early departures for a third of the non-special actors
    for i in range(2, n):
        r = rng.uniform()
        if r < 0.2:
            valid[i, : rng.integers(1, 19)] = False
        elif r < 0.35:
            valid[i, rng.integers(5, 45):] = False
    # HiVT's scene frame at the AV (actor 0) at step 19
    av_index, agent_index = 0, 1
    origin = city[av_index, 19].copy()
    d = city[av_index, 19] - city[av_index, 18]
    theta = float(np.arctan2(d[1], d[0]))
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    pos = (city - origin) @ rot
    padding = ~valid
    padding[~valid[:, 19], 20:] = True
    few = valid[:, :20].sum(1) < 2
    padding[few, 20:] = True
    positions = np.where(padding[..., None], 0.0, pos).astype(np.float32)
    rotate_angles = np.zeros(n, dtype=np.float32)
    for i in range(n):
        idx = np.flatnonzero(~padding[i, :20])
        if len(idx) >= 2:
            h = positions[i, idx[-1]] - positions[i, idx[-2]]
            rotate_angles[i] = np.arctan2(h[1], h[0])
    bos = np.zeros((n, 20), dtype=bool)
    bos[:, 0] = ~padding[:, 0]
    bos[:, 1:] = padding[:, :19] & ~padding[:, 1:20]
    x = np.zeros((n, 50, 2), dtype=np.float32)
    fut = positions[:, 20:] - positions[:, 19:20]
    x[:, 20:] = np.where((padding[:, 19:20] | padding[:, 20:])[..., None], 0.0, fut)
    disp = positions[:, 1:20] - positions[:, :19]
    x[:, 1:20] = np.where((padding[:, :19] | padding[:, 1:20])[..., None], 0.0, disp)
    # lanes: short segments scattered around the actors
    lane_positions = rng.uniform(-extent - 20, extent + 20, size=(num_lanes, 2)).astype(np.float32)
    ang = rng.uniform(-np.pi, np.pi, size=num_lanes)
    lane_vectors = (np.stack([np.cos(ang), np.sin(ang)], -1) * rng.uniform(1, 5, (num_lanes, 1))).astype(np.float32)
    at19 = np.flatnonzero(~padding[:, 19])
    rel = lane_positions[:, None, :] - positions[None, at19, 19]
    li, ai = np.nonzero(np.linalg.norm(rel, axis=-1) < radius)
    lane_actor_index = np.stack([li, at19[ai]]).astype(np.int64)
    lane_actor_vectors = rel[li, ai].astype(np.float32)
    t = 50 if with_future else 20
    return Scene(
        seq_id=seq_id, city="MIA", split="train" if with_future else "test", source="synthetic",
        timestamps=np.arange(t, dtype=np.float64) * 0.1,
        track_ids=[f"t{i}" for i in range(n)],
        object_types=np.array([0, 1] + [2] * (n - 2), dtype=np.int8),
        av_index=av_index, agent_index=agent_index,
        city_positions=np.where(valid[:, :t, None], city[:, :t], 0.0).astype(np.float64),
        valid=valid[:, :t].copy(), origin=origin.astype(np.float64), theta=theta,
        positions=positions, padding_mask=padding, bos_mask=bos, rotate_angles=rotate_angles,
        x=x[:, :20].copy(), y=x[:, 20:].copy() if with_future else None,
        lane_positions=lane_positions, lane_vectors=lane_vectors,
        is_intersections=rng.uniform(size=num_lanes) < 0.2,
        turn_directions=rng.integers(0, 3, num_lanes).astype(np.int8),
        traffic_controls=rng.uniform(size=num_lanes) < 0.3,
        lane_actor_index=lane_actor_index, lane_actor_vectors=lane_actor_vectors,
    )


def random_scenes(seed: int, count: int, **kwargs: object) -> list[Scene]:
    rng = np.random.default_rng(seed)
    return [random_scene(rng, seq_id=i, **kwargs) for i in range(count)]  # type: ignore[arg-type]
