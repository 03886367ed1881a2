"""MCAP shards: exact round trip with mcap + the stored descriptor alone, Foxglove messages that parse,
one chunk per scene, a timeline with real relative timing, and errors that name the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from admbench.errors import AdmbenchError
from admbench.models.random_scene import random_scenes
from admbench.scene.contract import OBJECT_TYPES, Scene
from admbench.shards.mcap import SCENE_GAP_S, read_mcap_scenes, write_mcap_shard
from admbench.shards.mcap_schema import (
    ACTORS_TOPIC,
    LANES_TOPIC,
    METADATA_NAME,
    SCENE_TOPIC,
    TF_TOPIC,
    decode_scene,
    encode_scene,
    message_class_from_schema,
)
from tests.helpers.scenes import assert_same_scene


def _scenes() -> list[Scene]:
    scenes = random_scenes(3, 4, num_actors=9, num_lanes=30)
    # uneven timing, as in real files, and a test scene (no future, 20 timestamps)
    scenes[0].timestamps = np.cumsum(np.r_[315971499.0, np.full(49, 0.1)]).astype(np.float64)
    scenes[0].timestamps[30:] += 0.4
    for i, s in enumerate(scenes):
        s.seq_id = 100 + i
    test = scenes[3]
    test.split, test.y = "test", None
    test.timestamps = test.timestamps[:20].copy()
    test.city_positions = np.ascontiguousarray(test.city_positions[:, :20])
    test.valid = np.ascontiguousarray(test.valid[:, :20])
    test.padding_mask[:, 20:] = True
    test.validate()
    scenes[1].rows_at_now = np.arange(scenes[1].num_actors, dtype=np.int64)[::-1].copy()
    return scenes


def test_scene_message_round_trip_is_exact() -> None:
    for scene in _scenes():
        assert_same_scene(scene, decode_scene(encode_scene(scene)))


def test_mcap_round_trip_with_mcap_alone(tmp_path: Path) -> None:
    scenes = _scenes()
    path = tmp_path / "s.mcap"
    write_mcap_shard(scenes, path)
    assert not [p for p in tmp_path.iterdir() if p.name != "s.mcap"]  # no temporary left
    # a reader with only mcap + protobuf: class from the schema record, arrays from dtype/shape/bytes
    with open(path, "rb") as f:
        reader = make_reader(f)
        decoded = []
        for schema, _ch, msg in reader.iter_messages(topics=[SCENE_TOPIC]):
            cls = message_class_from_schema(schema.data, schema.name)
            m = cls.FromString(msg.data)
            arr = np.frombuffer(m.positions.data, dtype=m.positions.dtype).reshape(tuple(m.positions.shape))
            decoded.append((m.seq_id, arr))
        summary = reader.get_summary()
        metadata = [r for r in reader.iter_metadata() if r.name == METADATA_NAME]
    assert [d[0] for d in decoded] == [s.seq_id for s in scenes]
    for (_, arr), s in zip(decoded, scenes):
        assert np.array_equal(arr, s.positions)
    for a, b in zip(scenes, read_mcap_scenes(path)):
        assert_same_scene(a, b)
    assert summary.statistics.chunk_count == len(scenes)  # one chunk per scene
    assert [m.metadata["seq_id"] for m in metadata] == [str(s.seq_id) for s in scenes]
    assert metadata[3].metadata["split"] == "test"


def test_timeline_and_foxglove_messages(tmp_path: Path) -> None:
    scenes = _scenes()
    path = tmp_path / "s.mcap"
    write_mcap_shard(scenes, path, visualise=True)
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {int(m.metadata["seq_id"]): m.metadata for m in reader.iter_metadata()}
        actors: dict[int, list[tuple[int, SceneUpdate]]] = {}
        lanes = []
        for _schema, ch, msg in reader.iter_messages(topics=[ACTORS_TOPIC, LANES_TOPIC, TF_TOPIC]):
            if ch.topic == TF_TOPIC:
                tf = FrameTransform.FromString(msg.data)
                assert (tf.parent_frame_id, tf.child_frame_id) == ("map", "scene")
            elif ch.topic == LANES_TOPIC:
                lanes.append(SceneUpdate.FromString(msg.data))
            else:
                upd = SceneUpdate.FromString(msg.data)
                seq = next(k for k, m in meta.items()
                           if int(m["start_time_ns"]) <= msg.log_time <= int(m["end_time_ns"]))
                actors.setdefault(seq, []).append((msg.log_time, upd))
    first = scenes[0]
    times = [t for t, u in actors[first.seq_id] if u.entities[0].id == "actors"]
    # real relative timing within the scene, including the 0.4 s hole
    assert np.allclose(np.diff(times) / 1e9, np.diff(first.timestamps), atol=1e-6)
    # scenes laid end to end with a gap
    ends = sorted((int(m["start_time_ns"]), int(m["end_time_ns"])) for m in meta.values())
    assert all(b[0] - a[1] == int(SCENE_GAP_S * 1e9) for a, b in zip(ends, ends[1:]))
    # boxes: one per present actor at each step, at the scene-frame position, coloured by type
    steps = [u for _, u in actors[first.seq_id] if u.entities[0].id == "actors"]
    assert len(steps) == len(first.timestamps)
    for step, upd in enumerate(steps[:25]):
        present = np.flatnonzero(~first.padding_mask[:, step])
        cubes = upd.entities[0].cubes
        assert len(cubes) == len(present)
        got = np.array([[c.pose.position.x, c.pose.position.y] for c in cubes])
        assert np.allclose(got, first.positions[present, step])
        q = cubes[0].pose.orientation
        assert abs(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1) < 1e-9
    tracks = next(u for _, u in actors[first.seq_id] if u.entities[0].id == "tracks").entities[0].lines[0]
    assert len(tracks.points) == len(tracks.colors) and len(tracks.points) % 2 == 0
    lane_lines = lanes[0].entities[0].lines
    assert sum(len(li.points) for li in lane_lines) == 2 * first.num_lanes
    assert len(OBJECT_TYPES) == 3


def test_no_viz_writes_scene_channel_only(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    write_mcap_shard(_scenes(), path, visualise=False)
    with open(path, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert topics == {SCENE_TOPIC, TF_TOPIC}
    assert len(read_mcap_scenes(path)) == 4


def test_corrupt_and_missing_files_name_the_file(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    write_mcap_shard(_scenes()[:2], path, visualise=False)
    data = bytearray(path.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = b"\x00" * 64
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(AdmbenchError, match="bad.mcap"):
        read_mcap_scenes(bad)
    with pytest.raises(AdmbenchError, match="nope.mcap"):
        read_mcap_scenes(tmp_path / "nope.mcap")
