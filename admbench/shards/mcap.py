"""MCAP shards: the replay path. Scenes end to end on one timeline, viewable in Foxglove.

Per scene, starting at its own time offset on the shard's timeline (scenes follow each other
with :data:`SCENE_GAP_S` between them; within a scene the real TIMESTAMP differences are kept,
since real Argoverse sampling is not uniform):

- ``/tf``: ``foxglove.FrameTransform`` map -> scene (the HiVT scene frame in the city frame);
- ``/admbench/scene``: the whole scene, every array exact (:mod:`admbench.shards.mcap_schema`);
- ``/scene/lanes``: ``foxglove.SceneUpdate`` with the lane segments as line lists (optional);
- ``/scene/actors``: ``foxglove.SceneUpdate``, once the full tracks, then one update per
  timestamp with a box per present actor (optional);
- one MCAP metadata record ``admbench.scene`` (seq_id, city, split, source, counts, times).

Chunks are LZ4-compressed (half the CPU of zstd for ~13% more bytes: this is the replay path,
written beside Parquet on every conversion). Each scene's messages form their own chunk (the
writer is flushed at every scene boundary), so a reader seeking to one scene decompresses only
that scene.

The Foxglove messages are built with numpy: every box, point and colour is a fixed-size
protobuf record, so whole arrays of them are laid out as structured numpy records and
concatenated into the message bytes, instead of creating thousands of Python message objects
per scene. The result is ordinary protobuf that the generated Foxglove classes parse (tests do).
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from admbench import __version__
from admbench.errors import AdmbenchError
from admbench.scene.contract import OBJECT_TYPES, Scene
from admbench.scene.spec import ARGOVERSE1, ARGOVERSE2
from admbench.shards.mcap_schema import (
    ACTORS_TOPIC,
    LANES_TOPIC,
    MAP_FRAME,
    METADATA_NAME,
    SCENE_FRAME,
    SCENE_MESSAGE,
    SCENE_TOPIC,
    TF_TOPIC,
    decode_scene,
    encode_scene,
    file_descriptor_set,
    scene_schema_data,
)

SCENE_GAP_S = 1.0  # empty time between two scenes on the shard timeline
TIMELINE_START_NS = 1_000_000_000  # the first scene starts at t = 1 s
# box sizes (length, width, height) in metres and RGBA colours per drawn type: AV1's OBJECT_TYPES
# (an AV1 scene draws its own object types), then AV2's object types (an AV2 scene draws its AV as
# "AV", its focal track as "AGENT" and every other track by its AV2 type)
_BOX_SIZE = {"AV": (4.8, 2.0, 1.6), "AGENT": (4.5, 1.9, 1.5), "OTHERS": (4.2, 1.8, 1.4),
             "vehicle": (4.2, 1.8, 1.4), "pedestrian": (0.6, 0.6, 1.7), "motorcyclist": (2.0, 0.8, 1.5),
             "cyclist": (1.8, 0.6, 1.6), "bus": (12.0, 2.5, 3.2), "static": (1.0, 1.0, 1.0),
             "background": (1.0, 1.0, 1.0), "construction": (1.0, 1.0, 1.0),
             "riderless_bicycle": (1.8, 0.6, 1.0), "unknown": (1.0, 1.0, 1.0)}
_COLOR = {"AV": (0.1, 0.5, 1.0, 1.0), "AGENT": (1.0, 0.2, 0.2, 1.0), "OTHERS": (0.6, 0.6, 0.6, 1.0),
          "vehicle": (0.6, 0.6, 0.6, 1.0), "pedestrian": (0.2, 0.8, 0.3, 1.0), "motorcyclist": (0.9, 0.5, 0.1, 1.0),
          "cyclist": (0.9, 0.8, 0.1, 1.0), "bus": (0.5, 0.3, 0.8, 1.0), "static": (0.4, 0.4, 0.4, 1.0),
          "background": (0.4, 0.4, 0.4, 1.0), "construction": (0.8, 0.4, 0.0, 1.0),
          "riderless_bicycle": (0.7, 0.7, 0.3, 1.0), "unknown": (0.5, 0.5, 0.5, 1.0)}
_DRAWN_TYPES = OBJECT_TYPES + ARGOVERSE2.object_types
_LANE_COLOR = (0.75, 0.75, 0.75, 1.0)
_INTERSECTION_COLOR = (1.0, 0.7, 0.2, 1.0)
_FUTURE_ALPHA = 0.35


# --- fixed-size protobuf records, built with numpy -------------------------------------------------


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited protobuf field (submessage or bytes)."""
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _doubles(values: Sequence[float]) -> bytes:
    """A message of consecutive double fields 1..k (Vector3, Quaternion, Color), all written."""
    return b"".join(bytes([(i + 1) << 3 | 1]) + np.float64(v).tobytes() for i, v in enumerate(values))


def _records(n: int, parts: Sequence[bytes | np.ndarray]) -> bytes:
    """Concatenate ``n`` records, each the parts in order: constant bytes, per-record float64
    columns [n], or per-record byte strings (an ``S``-dtype array [n])."""
    if n == 0:
        return b""
    fields: list[tuple[str, str]] = []
    for i, part in enumerate(parts):
        if isinstance(part, bytes):
            fields.append((f"f{i}", f"S{len(part)}"))
        elif part.dtype.kind == "S":
            fields.append((f"f{i}", part.dtype.str))
        else:
            fields.append((f"f{i}", "<f8"))
    rec = np.empty(n, dtype=fields)
    for i, part in enumerate(parts):
        rec[f"f{i}"] = part
    return rec.tobytes()


def _point_records(field_number: int, xy: np.ndarray) -> bytes:
    """Repeated foxglove.Point3 (z = 0 omitted) under ``field_number``: 20 bytes each."""
    head = bytes([field_number << 3 | 2, 18, 0x09])
    return _records(len(xy), [head, xy[:, 0].astype(np.float64), b"\x11", xy[:, 1].astype(np.float64)])


def _color_table(field_number: int, colors: Sequence[Sequence[float]]) -> np.ndarray:
    """Pre-encoded repeated-Color records, one per palette entry, to be indexed per point/box."""
    return np.array([_field(field_number, _doubles(c)) for c in colors], dtype="S38")


def _line_list(xy_pairs: np.ndarray, color: Sequence[float] | None = None,
               point_colors: np.ndarray | None = None, thickness: float = 0.15) -> bytes:
    """A foxglove.LinePrimitive LINE_LIST from [K, 2, 2] segment end points."""
    head = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=thickness)
    head.pose.orientation.w = 1.0
    if color is not None:
        head.color.r, head.color.g, head.color.b, head.color.a = color
    body = head.SerializeToString() + _point_records(5, xy_pairs.reshape(-1, 2))
    if point_colors is not None:
        body += point_colors.tobytes()
    return body


def _entity(t_ns: int, entity_id: str, lines: Sequence[bytes] = (), cubes: bytes = b"",
            metadata: dict[str, str] | None = None) -> bytes:
    head = SceneEntity(
        timestamp=Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000),
        frame_id=SCENE_FRAME,
        id=entity_id,
        frame_locked=True,
        metadata=[KeyValuePair(key=k, value=v) for k, v in (metadata or {}).items()],
    )
    return head.SerializeToString() + b"".join(_field(11, line) for line in lines) + cubes


def _scene_update(*entities: bytes) -> bytes:
    return b"".join(_field(2, e) for e in entities)


_TYPE_COLORS = _color_table(7, [_COLOR[t] for t in _DRAWN_TYPES]
                            + [(*_COLOR[t][:3], _FUTURE_ALPHA) for t in _DRAWN_TYPES])
# per type: the size and colour submessages of a CubePrimitive, ready to paste
_CUBE_SIZE = np.array([_field(2, _doubles(_BOX_SIZE[t])) for t in _DRAWN_TYPES], dtype="S29")
_CUBE_COLOR = np.array([_field(3, _doubles(_COLOR[t])) for t in _DRAWN_TYPES], dtype="S38")


def _drawn_types(scene: Scene) -> np.ndarray:
    """int64 [N] index into _DRAWN_TYPES: AV1 object types as they are; AV2 types shifted past them,
    with the AV and the focal track drawn as AV1's AV and AGENT."""
    types = scene.object_types.astype(np.int64)
    if scene.spec.object_types == OBJECT_TYPES:  # Argoverse 1's vocabulary: drawn as it is
        return types
    types = types + len(OBJECT_TYPES)
    types[scene.av_index] = OBJECT_TYPES.index("AV")
    types[scene.agent_index] = OBJECT_TYPES.index("AGENT")
    return types
_CUBE_HEAD = bytes([8 << 3 | 2]) + _varint(136)  # SceneEntity.cubes, 136-byte CubePrimitive
_POSE_HEAD = bytes([1 << 3 | 2, 67, 1 << 3 | 2, 27])  # pose { position { ... 27 bytes
_ORIENT_HEAD = bytes([2 << 3 | 2, 36])  # orientation { ... 36 bytes
_CUBE_BYTES = len(_CUBE_HEAD) + 136


def _cubes(xy: np.ndarray, z: np.ndarray, yaw: np.ndarray, types: np.ndarray) -> bytes:
    """Repeated foxglove.CubePrimitive (SceneEntity field 8), one per row: 139 bytes each."""
    half = yaw.astype(np.float64) / 2
    zero = np.zeros(len(xy))
    return _records(len(xy), [
        _CUBE_HEAD + _POSE_HEAD + b"\x09", xy[:, 0].astype(np.float64), b"\x11", xy[:, 1].astype(np.float64),
        b"\x19", z, _ORIENT_HEAD + b"\x09", zero, b"\x11", zero, b"\x19", np.sin(half), b"\x21", np.cos(half),
        _CUBE_SIZE[types], _CUBE_COLOR[types],
    ])


# --- per-scene messages ----------------------------------------------------------------------------


def _headings(scene: Scene) -> np.ndarray:
    """Yaw per actor and step [N, S] in the scene frame: the last valid displacement, else rotate_angles."""
    pos = scene.positions.astype(np.float64)
    valid = ~scene.padding_mask
    d = np.zeros_like(pos)
    d[:, 1:] = pos[:, 1:] - pos[:, :-1]
    moving = valid.copy()
    moving[:, 0] = False
    moving[:, 1:] &= valid[:, :-1] & (np.hypot(d[:, 1:, 0], d[:, 1:, 1]) > 0.05)
    yaw = np.where(moving, np.arctan2(d[..., 1], d[..., 0]), np.nan)
    # carry the last known heading forward, starting from the actor's rotate angle
    idx = np.where(moving, np.arange(yaw.shape[1])[None, :], 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    carried = np.take_along_axis(yaw, idx, axis=1)
    return np.where(np.isnan(carried), scene.rotate_angles[:, None].astype(np.float64), carried)


def _lanes_update(scene: Scene, t_ns: int) -> bytes:
    seg = np.stack([scene.lane_positions, scene.lane_positions + scene.lane_vectors], axis=1)
    lines = []
    for mask, color in ((~scene.is_intersections, _LANE_COLOR), (scene.is_intersections, _INTERSECTION_COLOR)):
        if mask.any():
            lines.append(_line_list(seg[mask], color=color, thickness=0.1))
    meta = {"seq_id": str(scene.seq_id), "city": scene.city, "lane_segments": str(scene.num_lanes)}
    return _scene_update(_entity(t_ns, "lanes", lines, metadata=meta))


def _tracks_entity(scene: Scene, t_ns: int) -> bytes:
    """Every actor's whole track (observed steps opaque, future faded) as one line list."""
    valid = ~scene.padding_mask
    both = valid[:, 1:] & valid[:, :-1]
    actor, step = np.nonzero(both)
    if len(actor) == 0:
        return _entity(t_ns, "tracks")
    seg = np.stack([scene.positions[actor, step], scene.positions[actor, step + 1]], axis=1)
    palette = _drawn_types(scene)[actor] + len(_DRAWN_TYPES) * (step + 1 >= scene.spec.num_history)
    colors = _TYPE_COLORS[np.repeat(palette, 2)]
    return _entity(t_ns, "tracks", [_line_list(seg, point_colors=colors, thickness=0.2)])


def _actor_updates(scene: Scene, steps_ns: Sequence[int]) -> list[bytes]:
    """One SceneUpdate per timestamp with a box per present actor; all boxes encoded in one go."""
    present = ~scene.padding_mask[:, : len(steps_ns)]
    step, actor = np.nonzero(present.T)  # step-major, so each step's boxes are contiguous
    yaw = _headings(scene)[actor, step]
    types = _drawn_types(scene)[actor]
    z = np.array([_BOX_SIZE[t][2] / 2 for t in _DRAWN_TYPES])[types]
    cubes = _cubes(scene.positions[actor, step], z, yaw, types)
    ends = np.cumsum(np.bincount(step, minlength=len(steps_ns))) * _CUBE_BYTES
    starts = np.r_[0, ends[:-1]]
    return [_scene_update(_entity(t, "actors", cubes=cubes[a:b], metadata={"step": str(i)}))
            for i, (t, a, b) in enumerate(zip(steps_ns, starts.tolist(), ends.tolist()))]


def _frame_transform(scene: Scene, t_ns: int) -> bytes:
    msg = FrameTransform(parent_frame_id=MAP_FRAME, child_frame_id=SCENE_FRAME)
    msg.timestamp.seconds, msg.timestamp.nanos = t_ns // 1_000_000_000, t_ns % 1_000_000_000
    msg.translation.x, msg.translation.y = float(scene.origin[0]), float(scene.origin[1])
    msg.rotation.z, msg.rotation.w = float(np.sin(scene.theta / 2)), float(np.cos(scene.theta / 2))
    return msg.SerializeToString()


# --- files -----------------------------------------------------------------------------------------


def write_mcap_shard(scenes: Sequence[Scene], path: Path, visualise: bool = True,
                     overlays: Mapping[str, Callable[[int, Scene, int], bytes | None]] | None = None) -> None:
    """Write ``scenes`` to one MCAP file at ``path`` (temporary name, then rename).

    With ``visualise=False`` only ``/tf`` and ``/admbench/scene`` are written (the replay data
    without the Foxglove drawing), which is several times faster.

    ``overlays`` adds channels drawn over the scenes (e.g. model predictions): topic ->
    ``f(index, scene, t0_ns)`` returning a serialised ``foxglove.SceneUpdate`` (scene frame) or None,
    written once at the scene's start time.
    """
    from admbench.core.atomic import write_atomic

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as stream:
            writer = Writer(stream, chunk_size=1 << 30, compression=CompressionType.LZ4)
            writer.start(profile="", library=f"admbench {__version__}")
            with_dataset = any(s.dataset != ARGOVERSE1.name for s in scenes)
            scene_schema = writer.register_schema(SCENE_MESSAGE, SchemaEncoding.Protobuf,
                                                  scene_schema_data(with_dataset))
            tf_schema = writer.register_schema(
                "foxglove.FrameTransform", SchemaEncoding.Protobuf, file_descriptor_set(FrameTransform.DESCRIPTOR.file)
            )
            ch_scene = writer.register_channel(SCENE_TOPIC, MessageEncoding.Protobuf, scene_schema)
            ch_tf = writer.register_channel(TF_TOPIC, MessageEncoding.Protobuf, tf_schema)
            if visualise or overlays:
                su_schema = writer.register_schema(
                    "foxglove.SceneUpdate", SchemaEncoding.Protobuf, file_descriptor_set(SceneUpdate.DESCRIPTOR.file)
                )
            ch_overlays = {topic: (writer.register_channel(topic, MessageEncoding.Protobuf, su_schema), make)
                           for topic, make in (overlays or {}).items()}
            if visualise:
                ch_lanes = writer.register_channel(LANES_TOPIC, MessageEncoding.Protobuf, su_schema)
                ch_actors = writer.register_channel(ACTORS_TOPIC, MessageEncoding.Protobuf, su_schema)
            t0 = TIMELINE_START_NS
            for index, scene in enumerate(scenes):
                rel = np.round((scene.timestamps - scene.timestamps[0]) * 1e9).astype(np.int64)
                steps = t0 + rel
                writer.add_message(ch_tf, t0, _frame_transform(scene, t0), t0)
                writer.add_message(ch_scene, t0, encode_scene(scene), t0)
                for ch_overlay, make in ch_overlays.values():
                    update = make(index, scene, t0)
                    if update is not None:
                        writer.add_message(ch_overlay, t0, update, t0)
                if visualise:
                    writer.add_message(ch_lanes, t0, _lanes_update(scene, t0), t0)
                    writer.add_message(ch_actors, t0, _scene_update(_tracks_entity(scene, t0)), t0)
                    times = steps.tolist()
                    for step, (t, update) in enumerate(zip(times, _actor_updates(scene, times))):
                        writer.add_message(ch_actors, t, update, t, sequence=step)
                writer.flush()  # one chunk per scene
                writer.add_metadata(METADATA_NAME, {
                    **({"dataset": scene.dataset, "scenario_id": scene.scenario_id or ""}
                       if scene.dataset != ARGOVERSE1.name else {}),
                    "index": str(index),
                    "seq_id": str(scene.seq_id),
                    "city": scene.city,
                    "split": scene.split,
                    "source": scene.source,
                    "num_actors": str(scene.num_actors),
                    "num_lanes": str(scene.num_lanes),
                    "num_timestamps": str(len(scene.timestamps)),
                    "start_time_ns": str(t0),
                    "end_time_ns": str(int(steps[-1])),
                })
                t0 = int(steps[-1]) + int(SCENE_GAP_S * 1e9)
            writer.finish()

    write_atomic(Path(path), write)


def iter_mcap_scenes(path: Path, data: bytes | memoryview | None = None) -> Iterator[Scene]:
    """The scenes of an MCAP shard in timeline order, decoded with the file's own schema record
    (from ``data`` when given: the file's bytes, read once and verified by the caller)."""
    path = Path(path)
    try:
        with open(path, "rb") if data is None else io.BytesIO(data) as stream:
            reader = make_reader(stream, validate_crcs=True)
            for schema, _channel, message in reader.iter_messages(topics=[SCENE_TOPIC]):
                if schema is None or schema.name != SCENE_MESSAGE or schema.encoding != SchemaEncoding.Protobuf:
                    raise AdmbenchError(f"channel {SCENE_TOPIC} does not carry {SCENE_MESSAGE} (protobuf)", path)
                yield decode_scene(message.data, schema.data, where=f"{path}: message at {message.log_time} ns")
    except FileNotFoundError as exc:
        raise AdmbenchError("file not found", path) from exc
    except (McapError, ValueError, EOFError, OSError, RuntimeError) as exc:  # lz4 raises RuntimeError
        raise AdmbenchError(f"not a readable MCAP shard ({type(exc).__name__}: {exc})", path) from exc


def read_mcap_scenes(path: Path, data: bytes | memoryview | None = None) -> list[Scene]:
    """All scenes of an MCAP shard, using only the ``mcap`` package and the stored descriptor."""
    return list(iter_mcap_scenes(path, data))
