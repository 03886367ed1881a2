"""The shard formats, written out: the MCAP scene message's field names, numbers and types (versions 1
and 2) and the Parquet (Arrow) schema of each dataset. A shard written today must read in any later
version, so none of these may change silently; a deliberate change edits this file and bumps the
format's version."""

from __future__ import annotations

import pytest
from google.protobuf import descriptor_pb2

from admbench.shards import mcap_schema
from admbench.shards.arrow_encode import scenes_to_table
from admbench.shards.arrow_schema import schema_for

_T = descriptor_pb2.FieldDescriptorProto
OPTIONAL, REPEATED = _T.LABEL_OPTIONAL, _T.LABEL_REPEATED

TENSOR = [("dtype", 1, _T.TYPE_STRING, OPTIONAL), ("shape", 2, _T.TYPE_UINT64, REPEATED),
          ("data", 3, _T.TYPE_BYTES, OPTIONAL), ("as_dtype", 4, _T.TYPE_STRING, OPTIONAL)]

SCENE_V1 = [
    ("version", 1, _T.TYPE_UINT32, OPTIONAL),
    ("seq_id", 2, _T.TYPE_INT64, OPTIONAL),
    ("city", 3, _T.TYPE_STRING, OPTIONAL),
    ("split", 4, _T.TYPE_STRING, OPTIONAL),
    ("source", 5, _T.TYPE_STRING, OPTIONAL),
    ("track_ids", 6, _T.TYPE_STRING, REPEATED),
    ("av_index", 7, _T.TYPE_INT32, OPTIONAL),
    ("agent_index", 8, _T.TYPE_INT32, OPTIONAL),
    ("theta", 9, _T.TYPE_DOUBLE, OPTIONAL),
    ("timestamps", 10, _T.TYPE_MESSAGE, OPTIONAL),
    ("object_types", 11, _T.TYPE_MESSAGE, OPTIONAL),
    ("city_positions", 12, _T.TYPE_MESSAGE, OPTIONAL),
    ("valid", 13, _T.TYPE_MESSAGE, OPTIONAL),
    ("origin", 14, _T.TYPE_MESSAGE, OPTIONAL),
    ("positions", 15, _T.TYPE_MESSAGE, OPTIONAL),
    ("padding_mask", 16, _T.TYPE_MESSAGE, OPTIONAL),
    ("bos_mask", 17, _T.TYPE_MESSAGE, OPTIONAL),
    ("rotate_angles", 18, _T.TYPE_MESSAGE, OPTIONAL),
    ("x", 19, _T.TYPE_MESSAGE, OPTIONAL),
    ("y", 20, _T.TYPE_MESSAGE, OPTIONAL),
    ("lane_positions", 21, _T.TYPE_MESSAGE, OPTIONAL),
    ("lane_vectors", 22, _T.TYPE_MESSAGE, OPTIONAL),
    ("is_intersections", 23, _T.TYPE_MESSAGE, OPTIONAL),
    ("turn_directions", 24, _T.TYPE_MESSAGE, OPTIONAL),
    ("traffic_controls", 25, _T.TYPE_MESSAGE, OPTIONAL),
    ("lane_actor_index", 26, _T.TYPE_MESSAGE, OPTIONAL),
    ("lane_actor_vectors", 27, _T.TYPE_MESSAGE, OPTIONAL),
    ("rows_at_19", 28, _T.TYPE_MESSAGE, OPTIONAL),
]
SCENE_V2 = SCENE_V1 + [
    ("dataset", 29, _T.TYPE_STRING, OPTIONAL),
    ("scenario_id", 30, _T.TYPE_STRING, OPTIONAL),
    ("categories", 31, _T.TYPE_MESSAGE, OPTIONAL),
]


def _messages(with_dataset: bool) -> dict[str, list[tuple[str, int, int, int]]]:
    fds = descriptor_pb2.FileDescriptorSet.FromString(mcap_schema.scene_schema_data(with_dataset))
    (file,) = fds.file
    assert (file.name, file.package, file.syntax) == ("admbench/scene.proto", "admbench", "proto3")
    out = {}
    for msg in file.message_type:
        out[msg.name] = [(f.name, f.number, f.type, f.label) for f in msg.field]
        for f in msg.field:
            if f.type == _T.TYPE_MESSAGE:
                assert f.type_name == ".admbench.Tensor", f.name
    return out


@pytest.mark.parametrize("with_dataset, scene", [(False, SCENE_V1), (True, SCENE_V2)], ids=["v1-av1", "v2-av2"])
def test_mcap_scene_message_fields(with_dataset: bool, scene: list) -> None:
    assert _messages(with_dataset) == {"Tensor": TENSOR, "Scene": scene}


def test_mcap_names_and_versions() -> None:
    assert (mcap_schema.SCENE_MESSAGE, mcap_schema.SCENE_MESSAGE_VERSION, mcap_schema.DATASET_MESSAGE_VERSION) == (
        "admbench.Scene", 1, 2)
    assert (mcap_schema.SCENE_TOPIC, mcap_schema.LANES_TOPIC, mcap_schema.ACTORS_TOPIC, mcap_schema.TF_TOPIC) == (
        "/admbench/scene", "/scene/lanes", "/scene/actors", "/tf")
    assert (mcap_schema.MAP_FRAME, mcap_schema.SCENE_FRAME, mcap_schema.METADATA_NAME) == (
        "map", "scene", "admbench.scene")
    assert mcap_schema.OPTIONAL_ARRAYS == {"y", "rows_at_19"}


def _parquet(history: int, steps: int) -> list[tuple[str, str, bool, dict[bytes, bytes] | None]]:
    shape = {b"shape": b"N"}
    return [
        ("seq_id", "int64", False, None),
        ("city", "string", False, None),
        ("split", "string", False, None),
        ("source", "string", False, None),
        ("timestamps", "list<item: double>", False, {b"shape": b"T"}),
        ("track_ids", "list<item: string>", False, shape),
        ("object_types", "list<item: int8>", False, shape),
        ("av_index", "int32", False, None),
        ("agent_index", "int32", False, None),
        ("valid", "list<item: bool>", False, {b"shape": b"N,T"}),
        ("city_positions", "list<item: double>", False, {b"shape": b"N,T,2"}),
        ("rows_at_19", "list<item: int32>", True, {b"shape": b"K"}),
        ("origin", "fixed_size_list<item: double>[2]", False, None),
        ("theta", "double", False, None),
        ("positions", "list<item: float>", False, {b"shape": f"N,{steps},2".encode()}),
        ("padding_mask", "list<item: bool>", False, {b"shape": f"N,{steps}".encode()}),
        ("bos_mask", "list<item: bool>", False, {b"shape": f"N,{history}".encode()}),
        ("rotate_angles", "list<item: float>", False, shape),
        ("has_future", "bool", False, None),
        ("lane_positions", "list<item: float>", False, {b"shape": b"L,2"}),
        ("lane_flags", "list<item: uint8>", False, {b"shape": b"L"}),
        ("lane_vector_rest", "list<item: float>", False, {b"shape": b"L_rest,2"}),
        ("lane_actor_lane", "binary", False,
         {b"shape": b"E", b"dtype": b"<u2", b"coding": b"first value, then differences"}),
        ("lane_actor_actor", "binary", False, {b"shape": b"E", b"dtype": b"<u2"}),
    ]


PARQUET = {
    "argoverse1": (_parquet(20, 50), {b"admbench.schema_version": b"4"}),
    "argoverse2": (_parquet(50, 110) + [("categories", "list<item: int8>", False, {b"shape": b"N"}),
                                        ("scenario_id", "string", False, None)],
                   {b"admbench.schema_version": b"5", b"admbench.dataset": b"argoverse2"}),
}


def _fields(schema) -> list[tuple[str, str, bool, dict[bytes, bytes] | None]]:  # noqa: ANN001 - pa.Schema
    return [(f.name, str(f.type), f.nullable, f.metadata) for f in schema]


@pytest.mark.parametrize("dataset", list(PARQUET))
def test_parquet_schema_of_each_dataset(dataset: str) -> None:
    fields, keys = PARQUET[dataset]
    schema = schema_for(dataset)
    assert _fields(schema) == fields
    meta = dict(schema.metadata)
    assert set(meta) == set(keys) | {b"admbench.version"}
    assert {k: meta[k] for k in keys} == keys


def test_a_written_table_has_the_schema() -> None:
    """What the writer produces, not only what the schema module declares."""
    import numpy as np

    from admbench.models.random_scene import random_scene

    table = scenes_to_table([random_scene(np.random.default_rng(0), num_actors=4, num_lanes=6)])
    assert _fields(table.schema) == PARQUET["argoverse1"][0]
    assert table.schema.metadata[b"admbench.schema_version"] == b"4"
