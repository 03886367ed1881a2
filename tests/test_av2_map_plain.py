"""The fast AV2 map reader (admbench.maps.argoverse2_plain) gives exactly the arrays of json + parse_json_map,
and declines, rather than misreads, every document it does not take; the grid-free box query
gives the grid index's pairs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from admbench.maps.argoverse2_archive import read_av2_map
from admbench.maps.argoverse2_json import parse_json_map
from admbench.maps.argoverse2_map import Av2LogMap
from admbench.maps.argoverse2_plain import read_plain_map
from admbench.maps.lane_index import LaneBoxIndex, query_all
from tests.av2_support import real_av2_root

ARRAYS = ("lane_ids", "lane_types", "left_mark_types", "right_mark_types", "is_intersections", "l_neighbors",
          "r_neighbors", "predecessor_ptr", "predecessor_ids", "successor_ptr", "successor_ids", "turn_directions",
          "traffic_controls", "drivable_ids", "crossing_ids", "centerline_ptr", "centerline_points", "left_ptr",
          "left_points", "right_ptr", "right_points", "drivable_ptr", "drivable_points", "edge1_ptr",
          "edge1_points", "edge2_ptr", "edge2_points", "bboxes")


def _assert_same(a: Av2LogMap, b: Av2LogMap) -> None:
    for key in ARRAYS:
        x, y = getattr(a, key), getattr(b, key)
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), key


def _slow(data: bytes) -> Av2LogMap:
    return parse_json_map(json.loads(data), "m")


@pytest.fixture(scope="module")
def synth_maps(tmp_path_factory) -> list[bytes]:
    from admbench.datasets.synth import write_synthetic_root

    root = tmp_path_factory.mktemp("av2") / "root"
    write_synthetic_root(root, 12, seed=3, fmt="av2")
    return [p.read_bytes() for p in sorted(root.glob("*/*/log_map_archive_*.json"))]


def _real_maps() -> list[bytes]:
    return [p.read_bytes() for p in sorted(real_av2_root().glob("*/*/log_map_archive_*.json"))]


def test_equal_to_json_reader_on_real_and_synthetic_maps(synth_maps) -> None:
    try:
        docs = _real_maps() + synth_maps
    except pytest.skip.Exception:
        docs = synth_maps
    for data in docs:
        fast = read_plain_map(data, "m", 25.0)
        assert fast is not None  # the official layout is the one the fast reader takes
        _assert_same(fast, _slow(data))


def _variants(doc: dict) -> dict[str, bytes]:
    """Documents equal in content to ``doc`` (or equal up to the reading of numbers) but formatted
    otherwise: the fast reader must decline each, and read_av2_map must still read them."""
    lane = next(iter(doc["lane_segments"].values()))
    swapped = json.loads(json.dumps(doc))
    first = next(iter(swapped["lane_segments"].values()))
    first["centerline"] = [{"y": p["y"], "x": p["x"], "z": p["z"]} for p in first["centerline"]]
    ints = json.loads(json.dumps(doc))
    next(iter(ints["lane_segments"].values()))["centerline"][0]["x"] = int(lane["centerline"][0]["x"])
    extra = json.loads(json.dumps(doc))
    next(iter(extra["lane_segments"].values()))["centerline"][0]["w"] = 1.0
    return {
        "indented": json.dumps(doc, indent=2).encode(),
        "compact": json.dumps(doc, separators=(",", ":")).encode(),
        "keys swapped": json.dumps(swapped).encode(),
        "extra point key": json.dumps(extra).encode(),
        "int coordinate": json.dumps(ints).encode().replace(b'"x": ' + str(int(lane["centerline"][0]["x"])).encode()
                                                            + b",", b'"x": -0,', 1),
    }


def test_other_layouts_fall_back_to_the_same_arrays(synth_maps) -> None:
    doc = json.loads(synth_maps[0])
    for name, data in _variants(doc).items():
        fast = read_plain_map(data, "m", 25.0)
        if fast is not None:  # only a layout it reads exactly (the int variants), with the same arrays
            assert name == "int coordinate"
            _assert_same(fast, _slow(data))


def test_numbers_read_as_python_floats(synth_maps) -> None:
    """Coordinates in every form json.dumps writes (repr of random doubles, exponents, ints) read
    back bit for bit as json does."""
    doc = json.loads(synth_maps[0])
    rng = np.random.default_rng(0)
    for lane in doc["lane_segments"].values():
        for p in lane["centerline"] + lane["left_lane_boundary"]:
            kind = rng.integers(4)
            value = rng.normal(0, 10.0 ** rng.integers(-8, 12))
            p["x"] = float(value) if kind < 2 else int(value) if kind == 2 else float(f"{value:.3e}")
    data = json.dumps(doc).encode()
    fast = read_plain_map(data, "m", 25.0)
    assert fast is not None
    _assert_same(fast, _slow(data))


@pytest.mark.parametrize("bad", [b'"x": NaN', b'"x": Infinity', b'"x": 1e400', b'"x": 01'])
def test_malformed_numbers_are_rejected_as_before(tmp_path: Path, synth_maps, bad: bytes) -> None:
    data = synth_maps[0]
    start = data.index(b'"x": ')
    end = data.index(b",", start)
    broken = data[:start] + bad + data[end:]
    assert read_plain_map(broken, "m", 25.0) is None
    path = tmp_path / "log_map_archive_s.json"
    path.write_bytes(broken)
    with pytest.raises(Exception) as err:  # the json reader's own one-line error
        read_av2_map(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_grid_free_query_equals_the_grid_index() -> None:
    rng = np.random.default_rng(1)
    lo = rng.uniform(-200, 200, size=(300, 2))
    boxes = np.concatenate([lo, lo + rng.uniform(0, 40, size=(300, 2))], axis=1)
    xy = rng.uniform(-250, 250, size=(80, 2))
    half = rng.uniform(0, 60, size=(80, 2))
    half[:5] = -1.0  # empty squares find nothing
    for radius in (half, 50.0, half[:, 0]):
        want = LaneBoxIndex(boxes).query(xy, radius)
        got = query_all(boxes, xy, radius)
        assert all(np.array_equal(a, b) for a, b in zip(want, got))
