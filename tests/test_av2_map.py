"""The AV2 map reader against av2's ArgoverseStaticMap on the real scenario maps, and its rejections."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from admbench.datasets.argoverse2.layout import scenario_files
from admbench.errors import AdmbenchError
from admbench.maps.argoverse2_archive import read_av2_map
from admbench.maps.argoverse2_map import LANE_MARK_TYPES, LANE_TYPES
from admbench.maps.lane_index import overlaps_official
from tests.av2_support import real_av2_root, real_cases

CASES = real_cases()
IDS = [f"{s}-{f.name[:8]}" for s, f in CASES]


@pytest.mark.parametrize(("split", "folder"), CASES, ids=IDS)
def test_equal_to_av2_static_map(split: str, folder: Path) -> None:
    map_api = pytest.importorskip("av2.map.map_api")
    files = scenario_files(folder, split)
    ours = read_av2_map(files.map, scenario_id=files.scenario_id)
    ref = map_api.ArgoverseStaticMap.from_json(files.map)
    doc = json.loads(files.map.read_text())
    assert list(ours.lane_ids) == list(ref.vector_lane_segments)  # JSON order, as av2 iterates
    for row, (lid, seg) in enumerate(ref.vector_lane_segments.items()):
        np.testing.assert_array_equal(ours.left_boundary(row), seg.left_lane_boundary.xyz)
        np.testing.assert_array_equal(ours.right_boundary(row), seg.right_lane_boundary.xyz)
        # the centerline read is the JSON's (QCNet's reading), not av2's interpolated one
        json_centerline = [[p["x"], p["y"], p["z"]] for p in doc["lane_segments"][str(lid)]["centerline"]]
        np.testing.assert_array_equal(ours.centerline(row), np.array(json_centerline))
        assert LANE_TYPES[ours.lane_types[row]] == seg.lane_type.value
        assert LANE_MARK_TYPES[ours.left_mark_types[row]] == seg.left_mark_type.value
        assert LANE_MARK_TYPES[ours.right_mark_types[row]] == seg.right_mark_type.value
        assert bool(ours.is_intersections[row]) == seg.is_intersection == ref.lane_is_in_intersection(lid)
        assert list(ours.predecessors(row)) == seg.predecessors
        assert list(ours.successors(row)) == seg.successors == ref.get_lane_segment_successor_ids(lid)
        assert (None if ours.l_neighbors[row] < 0 else int(ours.l_neighbors[row])) == seg.left_neighbor_id
        assert (None if ours.r_neighbors[row] < 0 else int(ours.r_neighbors[row])) == seg.right_neighbor_id
    assert list(ours.drivable_ids) == list(ref.vector_drivable_areas)
    for i, area in enumerate(ref.vector_drivable_areas.values()):
        np.testing.assert_array_equal(ours.drivable_area(i), area.xyz)
    assert list(ours.crossing_ids) == list(ref.vector_pedestrian_crossings)
    for i, pc in enumerate(ref.vector_pedestrian_crossings.values()):
        e1, e2 = ours.crossing_edges(i)
        np.testing.assert_array_equal(e1, pc.edge1.xyz)
        np.testing.assert_array_equal(e2, pc.edge2.xyz)


@pytest.mark.parametrize(("split", "folder"), CASES, ids=IDS)
def test_box_query_contains_av2_nearby(split: str, folder: Path) -> None:
    """Box query = brute-force box overlap, and a superset of av2's get_nearby_lane_segments."""
    map_api = pytest.importorskip("av2.map.map_api")
    files = scenario_files(folder, split)
    ours = read_av2_map(files.map)
    ref = map_api.ArgoverseStaticMap.from_json(files.map)
    rng = np.random.default_rng(0)
    lo, hi = ours.bboxes[:, :2].min(0) - 20, ours.bboxes[:, 2:].max(0) + 20
    queries = rng.uniform(lo, hi, size=(6, 2))
    for radius in (10.0, 50.0):
        q_idx, rows = ours.lane_rows_in_boxes(queries, radius)
        for q, xy in enumerate(queries):
            got = rows[q_idx == q]
            brute = np.flatnonzero(overlaps_official(ours.bboxes, xy[0] - radius, xy[1] - radius,
                                                     xy[0] + radius, xy[1] + radius))
            np.testing.assert_array_equal(got, brute)
            nearby = {s.id for s in ref.get_nearby_lane_segments(xy, radius)}
            assert nearby <= set(ours.lane_ids[got].tolist())


def _real_doc() -> tuple[dict, str]:
    root = real_av2_root()
    files = scenario_files(next((root / "train").iterdir()), "train")
    return json.loads(files.map.read_text()), files.scenario_id


def _first(table: dict) -> dict:
    return next(iter(table.values()))


def _defects():
    def not_object(d):
        return [], "expected a JSON object"

    def no_lanes(d):
        del d["lane_segments"]
        return d, "missing key(s) lane_segments"

    def id_mismatch(d):
        _first(d["lane_segments"])["id"] = 1
        return d, "ids that do not match"

    def lacks_key(d):
        del _first(d["lane_segments"])["successors"]
        return d, "lacks successors"

    def bad_lane_type(d):
        _first(d["lane_segments"])["lane_type"] = "TRAM"
        return d, "unknown lane_type 'TRAM'"

    def bad_mark(d):
        _first(d["lane_segments"])["left_lane_mark_type"] = "PURPLE"
        return d, "unknown left_lane_mark_type 'PURPLE'"

    def short_line(d):
        lane = _first(d["lane_segments"])
        lane["centerline"] = lane["centerline"][:1]
        return d, "centerline has 1 point(s)"

    def bad_point(d):
        _first(d["lane_segments"])["right_lane_boundary"][1] = {"x": 1.0, "y": "a", "z": 0.0}
        return d, "right_lane_boundary point 1 is not"

    def nonfinite(d):
        _first(d["drivable_areas"])["area_boundary"][0]["x"] = float("inf")
        return d, "area_boundary point 0 is not"

    def bad_neighbor(d):
        _first(d["lane_segments"])["left_neighbor_id"] = "x"
        return d, "left_neighbor_id 'x' is neither null nor a lane id"

    def bad_flag(d):
        _first(d["lane_segments"])["is_intersection"] = "no"
        return d, "is_intersection is not true/false"

    return [not_object, no_lanes, id_mismatch, lacks_key, bad_lane_type, bad_mark, short_line, bad_point,
            nonfinite, bad_neighbor, bad_flag]


@pytest.mark.parametrize("defect", _defects(), ids=lambda f: f.__name__)
def test_rejections_name_the_file(tmp_path: Path, defect) -> None:
    doc, sid = _real_doc()
    bad, message = defect(doc)
    path = tmp_path / f"log_map_archive_{sid}.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(AdmbenchError) as err:
        read_av2_map(path, scenario_id=sid)
    text = str(err.value)
    assert text.startswith(str(path)) and message in text and "\n" not in text


def test_file_level_rejections(tmp_path: Path) -> None:
    path = tmp_path / "log_map_archive_abc.json"
    with pytest.raises(AdmbenchError, match="map file not found"):
        read_av2_map(path)
    path.write_text("{not json")
    with pytest.raises(AdmbenchError, match="not valid JSON"):
        read_av2_map(path)
    with pytest.raises(AdmbenchError, match="does not match scenario xyz"):
        read_av2_map(path, scenario_id="xyz")
