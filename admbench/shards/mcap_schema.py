"""MCAP channel schemas: topic names, frames, and the self-describing scene message.

The scene tensors travel on one channel (:data:`SCENE_TOPIC`) as a protobuf message whose
descriptor is built here at runtime (no ``.proto`` file, no generated code) and stored in the
MCAP file as a ``FileDescriptorSet``.  A reader that has only the ``mcap`` package and
``protobuf`` can rebuild the message class from the schema record and get every array back
bit-exactly: each array is a ``Tensor`` holding its numpy dtype string (``"<f4"``, ``"|b1"``...),
its shape and its raw little-endian bytes (integer arrays narrowed to the smallest integer type
holding their values, with ``as_dtype`` naming the type to widen back to).  Raw bytes rather than packed repeated numbers,
because encoding and decoding them is a memory copy (the converter writes this channel even
with visualisation off), and because they keep float32 and int8 arrays exact without
relying on how each protobuf runtime widens numbers.

Datasets. Argoverse 1 scenes use message version 1, whose descriptor is unchanged (so AV1 MCAP
shards stay byte for byte what they were). Scenes of another dataset (Argoverse 2) use version 2:
the same fields plus ``dataset``, ``scenario_id`` and the ``categories`` tensor, appended after the
version-1 field numbers; the dataset decides the time axis the arrays are checked against.

Visualisation uses Foxglove's well-known schemas (``foxglove.SceneUpdate``,
``foxglove.FrameTransform``), also stored as ``FileDescriptorSet``s, so Foxglove needs no plugin.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.message import DecodeError, Message

from admbench.errors import AdmbenchError
from admbench.scene.contract import Scene
from admbench.scene.spec import ARGOVERSE1

SCENE_TOPIC = "/admbench/scene"
LANES_TOPIC = "/scene/lanes"
ACTORS_TOPIC = "/scene/actors"
TF_TOPIC = "/tf"
MAP_FRAME = "map"  # the city frame of Argoverse 1 (x east, y north, metres)
SCENE_FRAME = "scene"  # HiVT's scene frame: AV at step now (19 for AV1, 49 for AV2), x along its heading

SCENE_MESSAGE = "admbench.Scene"
SCENE_MESSAGE_VERSION = 1  # bumped when the message's fields change meaning (Argoverse 1 scenes)
DATASET_MESSAGE_VERSION = 2  # version 1 + dataset, scenario_id, categories (Argoverse 2 scenes)
SCENE_PROTO_FILE = "admbench/scene.proto"
METADATA_NAME = "admbench.scene"  # name of the per-scene MCAP metadata record

# (field name, protobuf type) of the scalar fields, then the arrays, in field-number order.
_SCALARS: tuple[tuple[str, int, int], ...] = (
    # name, FieldDescriptorProto.Type, label
    ("version", descriptor_pb2.FieldDescriptorProto.TYPE_UINT32, 1),
    ("seq_id", descriptor_pb2.FieldDescriptorProto.TYPE_INT64, 1),
    ("city", descriptor_pb2.FieldDescriptorProto.TYPE_STRING, 1),
    ("split", descriptor_pb2.FieldDescriptorProto.TYPE_STRING, 1),
    ("source", descriptor_pb2.FieldDescriptorProto.TYPE_STRING, 1),
    ("track_ids", descriptor_pb2.FieldDescriptorProto.TYPE_STRING, 3),
    ("av_index", descriptor_pb2.FieldDescriptorProto.TYPE_INT32, 1),
    ("agent_index", descriptor_pb2.FieldDescriptorProto.TYPE_INT32, 1),
    ("theta", descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE, 1),
)
ARRAY_FIELDS: tuple[str, ...] = (
    "timestamps",
    "object_types",
    "city_positions",
    "valid",
    "origin",
    "positions",
    "padding_mask",
    "bos_mask",
    "rotate_angles",
    "x",
    "y",  # absent (no submessage) for the test split
    "lane_positions",
    "lane_vectors",
    "is_intersections",
    "turn_directions",
    "traffic_controls",
    "lane_actor_index",
    "lane_actor_vectors",
    "rows_at_19",  # Scene.rows_at_now (AV1's name for the last observed step); optional (may be None)
)
OPTIONAL_ARRAYS = frozenset({"y", "rows_at_19"})
# field name in the message -> Scene attribute, where the two differ (the message's names are the format's)
ATTRIBUTE_OF: dict[str, str] = {"rows_at_19": "rows_at_now"}
# version 2 appends these after the version-1 fields (string scalars, then tensors)
DATASET_SCALARS: tuple[str, ...] = ("dataset", "scenario_id")
DATASET_ARRAYS: tuple[str, ...] = ("categories",)


def _scene_file_proto(with_dataset: bool = False) -> descriptor_pb2.FileDescriptorProto:
    """The descriptor of admbench/scene.proto, written out field by field (version 2 with
    ``with_dataset``)."""
    fdp = descriptor_pb2.FileDescriptorProto(name=SCENE_PROTO_FILE, package="admbench", syntax="proto3")
    t = descriptor_pb2.FieldDescriptorProto
    tensor = fdp.message_type.add(name="Tensor")
    tensor.field.add(name="dtype", number=1, type=t.TYPE_STRING, label=t.LABEL_OPTIONAL)
    tensor.field.add(name="shape", number=2, type=t.TYPE_UINT64, label=t.LABEL_REPEATED)
    tensor.field.add(name="data", number=3, type=t.TYPE_BYTES, label=t.LABEL_OPTIONAL)
    # integer arrays are stored in the narrowest type that holds their values; as_dtype is the
    # array's own dtype to widen back to (exact), empty when data is stored as is
    tensor.field.add(name="as_dtype", number=4, type=t.TYPE_STRING, label=t.LABEL_OPTIONAL)
    scene = fdp.message_type.add(name="Scene")
    number = 0
    for number, (name, ftype, label) in enumerate(_SCALARS, start=1):
        scene.field.add(name=name, number=number, type=ftype, label=label)
    for offset, name in enumerate(ARRAY_FIELDS, start=number + 1):
        scene.field.add(
            name=name, number=offset, type=t.TYPE_MESSAGE, type_name=".admbench.Tensor", label=t.LABEL_OPTIONAL
        )
    if with_dataset:
        number = len(_SCALARS) + len(ARRAY_FIELDS)
        for offset, name in enumerate(DATASET_SCALARS, start=number + 1):
            scene.field.add(name=name, number=offset, type=t.TYPE_STRING, label=t.LABEL_OPTIONAL)
        for offset, name in enumerate(DATASET_ARRAYS, start=number + len(DATASET_SCALARS) + 1):
            scene.field.add(name=name, number=offset, type=t.TYPE_MESSAGE, type_name=".admbench.Tensor",
                            label=t.LABEL_OPTIONAL)
    return fdp


def file_descriptor_set(file: FileDescriptor) -> bytes:
    """A serialised FileDescriptorSet holding ``file`` and everything it imports (MCAP schema data)."""
    fds = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(f: FileDescriptor) -> None:
        if f.name in seen:
            return
        seen.add(f.name)
        for dep in f.dependencies:
            add(dep)
        f.CopyToProto(fds.file.add())

    add(file)
    return fds.SerializeToString()


@lru_cache(maxsize=2)
def _scene_pool_file(with_dataset: bool = False) -> FileDescriptor:
    pool = descriptor_pool.DescriptorPool()
    return pool.Add(_scene_file_proto(with_dataset))


def scene_schema_data(with_dataset: bool = False) -> bytes:
    """The FileDescriptorSet bytes stored as the schema of :data:`SCENE_TOPIC` (version 2: with
    ``with_dataset``, for scenes of a dataset other than Argoverse 1)."""
    return _scene_schema_bytes(with_dataset)


@lru_cache(maxsize=2)
def _scene_schema_bytes(with_dataset: bool = False) -> bytes:
    return file_descriptor_set(_scene_pool_file(with_dataset))


@lru_cache(maxsize=8)
def message_class_from_schema(schema_data: bytes, name: str = SCENE_MESSAGE) -> type[Message]:
    """Rebuild a message class from a FileDescriptorSet, as any reader of the MCAP file can."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for fdp in fds.file:
        pool.Add(fdp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def scene_message_class(with_dataset: bool = False) -> type[Message]:
    """The message class of :data:`SCENE_MESSAGE`, built from this module's own descriptor."""
    return message_class_from_schema(scene_schema_data(with_dataset))


def _narrow(arr: np.ndarray) -> np.ndarray:
    """int64/int32 arrays as int16/int32 when every value fits (lane-actor indices are most of a scene)."""
    if arr.dtype.kind != "i" or arr.dtype.itemsize <= 2 or arr.size == 0:
        return arr
    lo, hi = int(arr.min()), int(arr.max())
    for small in (np.int16, np.int32):
        info = np.iinfo(small)
        if np.dtype(small).itemsize < arr.dtype.itemsize and info.min <= lo and hi <= info.max:
            return arr.astype(small)
    return arr


def message_version(dataset: str) -> int:
    """The scene message version a dataset's shards are written with: Argoverse 1 keeps version 1 (its
    shards stay byte for byte what they were), every other dataset version 2 with the dataset fields."""
    return SCENE_MESSAGE_VERSION if dataset == ARGOVERSE1.name else DATASET_MESSAGE_VERSION


def encode_scene(scene: Scene) -> bytes:
    """Serialise a scene to an ``admbench.Scene`` message (arrays as dtype + shape + raw bytes;
    version 2 with the dataset fields for a scene that is not Argoverse 1)."""
    version = message_version(scene.dataset)
    extended = version == DATASET_MESSAGE_VERSION
    msg = scene_message_class(extended)(
        version=version,
        seq_id=int(scene.seq_id),
        city=scene.city,
        split=scene.split,
        source=scene.source,
        track_ids=list(scene.track_ids),
        av_index=int(scene.av_index),
        agent_index=int(scene.agent_index),
        theta=float(scene.theta),
    )
    if extended:
        msg.dataset, msg.scenario_id = scene.dataset, scene.scenario_id or ""
    for name in ARRAY_FIELDS + (DATASET_ARRAYS if extended else ()):
        arr = getattr(scene, ATTRIBUTE_OF.get(name, name))
        if arr is None:
            continue
        arr = np.ascontiguousarray(arr)
        if arr.dtype.byteorder == ">":
            arr = arr.astype(arr.dtype.newbyteorder("<"))
        tensor = getattr(msg, name)
        tensor.shape.extend(arr.shape)
        stored = _narrow(arr)
        if stored.dtype != arr.dtype:
            tensor.as_dtype = arr.dtype.str
        tensor.dtype = stored.dtype.str
        tensor.data = stored.tobytes()
    return msg.SerializeToString()


def decode_scene(data: bytes, schema_data: bytes | None = None, where: str = "scene message") -> Scene:
    """Parse an ``admbench.Scene`` message back into a validated :class:`Scene`.

    ``schema_data`` is the FileDescriptorSet from the MCAP schema record; without it this
    module's own descriptor is used.  Raises AdmbenchError naming ``where`` on any mismatch.
    """
    cls = message_class_from_schema(schema_data) if schema_data is not None else scene_message_class()
    try:
        msg = cls.FromString(data)
    except DecodeError as exc:
        raise AdmbenchError(f"{where}: not a valid {SCENE_MESSAGE} message ({exc})") from exc
    if msg.version not in (SCENE_MESSAGE_VERSION, DATASET_MESSAGE_VERSION):
        raise AdmbenchError(f"{where}: {SCENE_MESSAGE} version {msg.version}, expected {SCENE_MESSAGE_VERSION} "
                            f"or {DATASET_MESSAGE_VERSION}")
    extended = msg.version == DATASET_MESSAGE_VERSION
    if extended and not all(f in msg.DESCRIPTOR.fields_by_name for f in DATASET_SCALARS + DATASET_ARRAYS):
        raise AdmbenchError(f"{where}: {SCENE_MESSAGE} version 2 without its dataset fields in the schema")
    arrays: dict[str, np.ndarray | None] = {}
    for name in ARRAY_FIELDS + (DATASET_ARRAYS if extended else ()):
        if not msg.HasField(name):
            arrays[name] = None
            continue
        tensor = getattr(msg, name)
        try:
            arr = np.frombuffer(tensor.data, dtype=np.dtype(tensor.dtype)).reshape(tuple(tensor.shape))
            arr = arr.astype(np.dtype(tensor.as_dtype)) if tensor.as_dtype else arr.copy()
        except (TypeError, ValueError) as exc:
            raise AdmbenchError(f"{where}: field {name} does not match its dtype/shape ({exc})") from exc
        arrays[name] = arr
    missing = [n for n, a in arrays.items() if a is None and n not in OPTIONAL_ARRAYS | set(DATASET_ARRAYS)]
    if missing:
        raise AdmbenchError(f"{where}: fields missing: {', '.join(missing)}")
    scene = Scene(
        seq_id=int(msg.seq_id),
        city=msg.city,
        split=msg.split,
        source=msg.source,
        track_ids=list(msg.track_ids),
        av_index=int(msg.av_index),
        agent_index=int(msg.agent_index),
        theta=float(msg.theta),
        **{ATTRIBUTE_OF.get(n, n): a for n, a in arrays.items()},  # type: ignore[arg-type]
        **({"dataset": msg.dataset, "scenario_id": msg.scenario_id or None} if extended else {}),
    )
    scene.validate()
    return scene
