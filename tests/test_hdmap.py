"""HD map reader: real map facts, exact lane box query, drivable area, and every rejection."""

from __future__ import annotations

import json
import logging
import pickle
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from admbench.commands.maps import maps as maps_cli
from admbench.errors import AdmbenchError
from admbench.maps import hdmap
from admbench.maps.hdmap import CITY_IDS, HDMap, city_summary, load_city, map_filenames
from admbench.maps.lane_index import LaneBoxIndex

log = logging.getLogger(__name__)


# ---- the official rules, restated as plainly as possible (the references the code must match) ---


def official_box_query(bboxes: np.ndarray, x: float, y: float, r: float) -> np.ndarray:
    """manhattan_search.find_all_polygon_bboxes_overlapping_query_bbox, one query, as written there."""
    qx0, qx1, qy0, qy1 = x - r, x + r, y - r, y + r
    out = []
    for i, (bx0, by0, bx1, by1) in enumerate(bboxes.tolist()):
        x_in = (qx0 <= bx1 <= qx1) or (qx0 <= bx0 <= qx1) or (bx0 <= qx0 and qx0 <= qx1 and qx1 <= bx1)
        y_in = (qy0 <= by1 <= qy1) or (qy0 <= by0 <= qy1) or (by0 <= qy0 and qy0 <= qy1 and qy1 <= by1)
        if x_in and y_in:
            out.append(i)
    return np.array(out, dtype=np.int64)


def official_box_query_np(bboxes: np.ndarray, x: float, y: float, r: float) -> np.ndarray:
    """The same rule with the official array expressions (fast enough for thousands of points)."""
    qx0, qx1, qy0, qy1 = x - r, x + r, y - r, y + r
    b = bboxes
    x_in = ((qx0 <= b[:, 2]) & (b[:, 2] <= qx1)) | ((qx0 <= b[:, 0]) & (b[:, 0] <= qx1)) | (
        (b[:, 0] <= qx0) & (qx0 <= qx1) & (qx1 <= b[:, 2]))
    y_in = ((qy0 <= b[:, 3]) & (b[:, 3] <= qy1)) | ((qy0 <= b[:, 1]) & (b[:, 1] <= qy1)) | (
        (b[:, 1] <= qy0) & (qy0 <= qy1) & (qy1 <= b[:, 3]))
    return np.flatnonzero(x_in & y_in)


def official_raster(da: np.ndarray, se2: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """map_api.get_raster_layer_points_boolean, point by point."""
    out = []
    for x, y in xy.tolist():
        if not (np.isfinite(x) and np.isfinite(y)):  # officially undefined (int cast of NaN); here: off
            out.append(False)
            continue
        cx, cy = int(np.round(x)), int(np.round(y))
        ix = int(se2[0, 0] * cx + se2[0, 1] * cy + se2[0, 2])
        iy = int(se2[1, 0] * cx + se2[1, 1] * cy + se2[1, 2])
        out.append(0 < iy < da.shape[0] and 0 < ix < da.shape[1] and da[iy, ix] == 1)
    return np.array(out, dtype=bool)


def check_queries(cm: hdmap.CityMap, pts: np.ndarray, radius: float, slow: bool = False) -> int:
    q, rows = cm.lane_rows_in_boxes(pts, radius)
    ref = official_box_query if slow else official_box_query_np
    expect = [ref(cm.bboxes, float(x), float(y), radius) for x, y in pts]
    eq = np.concatenate([np.full(len(e), i, dtype=np.int64) for i, e in enumerate(expect)])
    np.testing.assert_array_equal(q, eq)
    np.testing.assert_array_equal(rows, np.concatenate(expect))
    return len(rows)


_COORD = st.sampled_from([-7.5, -3.0, -1.0, 0.0, 0.1, 0.30000000000000004, 1.0, 2.5, 4.0, 9.75, 10.0, 33.3])


@settings(max_examples=60, deadline=None)
@given(boxes=st.lists(st.tuples(_COORD, _COORD, _COORD, _COORD), min_size=1, max_size=25),
       queries=st.lists(st.tuples(_COORD, _COORD), min_size=1, max_size=12),
       radius=st.sampled_from([0.0, 0.1, 0.2, 1.0, 2.5, 3.0, 100.0]),
       cell=st.sampled_from([0.3, 1.0, 2.5, 7.0, 1000.0]))
def test_grid_index_equals_official_rule(boxes, queries, radius, cell) -> None:
    """Few distinct coordinates, so ties (touching edges) are the rule, with cells of every size."""
    b = np.array([[min(x0, x1), min(y0, y1), max(x0, x1), max(y0, y1)] for x0, y0, x1, y1 in boxes])
    q, rows = LaneBoxIndex(b, cell).query(np.array(queries), radius)
    expect = [official_box_query(b, x, y, radius) for x, y in queries]
    np.testing.assert_array_equal(rows, np.concatenate(expect))
    np.testing.assert_array_equal(q, np.concatenate([np.full(len(e), i) for i, e in enumerate(expect)]))


@pytest.mark.parametrize("chunk", [7, 1 << 18])
def test_grid_index_wide_queries_and_chunks(monkeypatch: pytest.MonkeyPatch, chunk: int) -> None:
    """Wide squares take the all-boxes path, narrow ones the grid; tiny chunks split both."""
    from admbench.maps import lane_index as hdmap_index

    monkeypatch.setattr(hdmap_index, "_MAX_PAIRS_PER_CHUNK", chunk)
    rng = np.random.default_rng(5)
    lo = rng.uniform(0, 100, (60, 2)).round(1)
    b = np.concatenate([lo, lo + rng.uniform(0, 8, (60, 2)).round(1)], axis=1)
    pts = rng.uniform(-10, 110, (80, 2)).round(1)
    radii = rng.choice([0.0, 0.5, 3.0, 10.0, 500.0], size=80)
    q, rows = LaneBoxIndex(b, 1.0).query(pts, radii)
    expect = [official_box_query(b, x, y, r) for (x, y), r in zip(pts.tolist(), radii.tolist())]
    np.testing.assert_array_equal(rows, np.concatenate(expect))
    np.testing.assert_array_equal(q, np.concatenate([np.full(len(e), i) for i, e in enumerate(expect)]))


# ---- a small synthetic city in the exact file formats -------------------------------------------


def _lanes() -> list[dict]:
    """A 5 x 4 grid of straight eastbound / northbound lanes on integer coordinates, plus a turn."""
    lanes = []
    lid = 1000
    for j in range(4):
        for i in range(5):
            lanes.append({"id": lid, "pts": [(10.0 * i, 10.0 * j), (10.0 * i + 5.0, 10.0 * j), (10.0 * i + 10.0, 10.0 * j)],
                          "turn": "NONE", "inter": False, "tc": False})
            lid += 1
    for i in range(5):
        lanes.append({"id": lid, "pts": [(10.0 * i, 0.0), (10.0 * i, 15.0), (10.0 * i, 30.0)],
                      "turn": "NONE", "inter": True, "tc": i % 2 == 0})
        lid += 1
    lanes.append({"id": 7, "pts": [(40.0, 30.0), (43.25, 32.5), (45.0, 37.125)], "turn": "LEFT", "inter": True, "tc": True})
    lanes.append({"id": 8, "pts": [(0.0, 30.0), (-3.5, 33.0)], "turn": "RIGHT", "inter": False, "tc": False})
    by_id = {ln["id"]: ln for ln in lanes}
    for ln in lanes:  # successors: a lane starting where this one ends
        ln["succ"] = [o["id"] for o in lanes if o is not ln and o["pts"][0] == ln["pts"][-1]]
        ln["pred"] = [o["id"] for o in lanes if o is not ln and o["pts"][-1] == ln["pts"][0]]
        ln["l"] = ln["id"] + 5 if ln["id"] + 5 in by_id and ln["id"] < 1015 else None
        ln["r"] = ln["id"] - 5 if ln["id"] - 5 in by_id and 1005 <= ln["id"] < 1020 else None
    return lanes


def _xml(lanes: list[dict]) -> str:
    node_of: dict[tuple[float, float], int] = {}
    for ln in lanes:
        for p in ln["pts"]:
            node_of.setdefault(p, len(node_of))
    out = ["<ArgoverseVectorMap>"]
    out += [f'<node id="{n}" x="{x!r}" y="{y!r}" />' for (x, y), n in node_of.items()]
    for ln in lanes:
        out.append(f'<way lane_id="{ln["id"]}">')
        out.append(f'<tag k="has_traffic_control" v="{ln["tc"]}" />')
        out.append(f'<tag k="turn_direction" v="{ln["turn"]}" />')
        out.append(f'<tag k="is_intersection" v="{ln["inter"]}" />')
        out.append(f'<tag k="l_neighbor_id" v="{ln["l"]}" />')
        out.append(f'<tag k="r_neighbor_id" v="{ln["r"]}" />')
        out += [f'<nd ref="{node_of[p]}" />' for p in ln["pts"]]
        out += [f'<tag k="predecessor" v="{p}" />' for p in ln["pred"]]
        out += [f'<tag k="successor" v="{s}" />' for s in ln["succ"]]
        out.append("</way>")
    out.append("</ArgoverseVectorMap>")
    return "\n".join(out) + "\n"


TABLE_PERM_SEED = 3


def write_synthetic_city(root: Path, city: str = "PIT") -> tuple[list[dict], np.ndarray]:
    """Write the six files; the table order is a permutation of the XML order (as allowed)."""
    lanes = _lanes()
    names = map_filenames(city)
    (root / names["vector_map"]).write_text(_xml(lanes))
    perm = np.random.default_rng(TABLE_PERM_SEED).permutation(len(lanes))
    boxes = np.array([[min(p[0] for p in ln["pts"]) - 2.0, min(p[1] for p in ln["pts"]) - 2.0,
                       max(p[0] for p in ln["pts"]) + 2.0, max(p[1] for p in ln["pts"]) + 2.0] for ln in lanes])
    np.save(root / names["bbox_table"], boxes[perm])
    (root / names["table_index"]).write_text(json.dumps({str(i): lanes[k]["id"] for i, k in enumerate(perm)}))
    da = np.random.default_rng(1).integers(0, 2, size=(60, 80)).astype(np.uint8)
    se2 = np.array([[1.0, 0.0, 10.0], [0.0, 1.0, 5.0], [0.0, 0.0, 1.0]])
    np.save(root / names["driveable_area"], da)
    np.save(root / names["city_se2"], se2)
    np.save(root / names["ground_height"], np.zeros_like(da))
    return lanes, perm


@pytest.fixture()
def synth_dir(tmp_path: Path) -> Path:
    write_synthetic_city(tmp_path, "PIT")
    return tmp_path


def test_synthetic_city_arrays_in_table_order(synth_dir: Path) -> None:
    lanes, perm = _lanes(), np.random.default_rng(TABLE_PERM_SEED).permutation(len(_lanes()))
    cm = HDMap(synth_dir)["PIT"]
    assert cm.num_lanes == len(lanes)
    for row, k in enumerate(perm):
        ln = lanes[k]
        assert cm.lane_ids[row] == ln["id"]
        np.testing.assert_array_equal(cm.centerline(row), np.array(ln["pts"]))
        assert hdmap.TURN_NAMES[cm.turn_directions[row]] == ln["turn"]
        assert cm.is_intersections[row] == ln["inter"] and cm.traffic_controls[row] == ln["tc"]
        assert cm.l_neighbors[row] == (-1 if ln["l"] is None else ln["l"])
        assert cm.r_neighbors[row] == (-1 if ln["r"] is None else ln["r"])
        assert cm.predecessors(row).tolist() == ln["pred"] and cm.successors(row).tolist() == ln["succ"]
    assert cm.turn_directions.dtype == np.int8 and cm.lane_ids.dtype == np.int64
    assert cm.centerline_ptr[-1] == len(cm.centerline_points)
    ids = cm.lane_ids[[5, 0, 3]]
    np.testing.assert_array_equal(cm.row_of(ids), [5, 0, 3])
    np.testing.assert_array_equal(cm.row_of([ids[0], 999_999], strict=False), [5, -1])
    with pytest.raises(KeyError):
        cm.row_of([999_999])
    s = city_summary(cm)
    assert (s["turn_left"], s["turn_right"], s["lanes"]) == (1, 1, len(lanes))
    assert s["with_left_neighbor"] == sum(ln["l"] is not None for ln in lanes)


def test_synthetic_box_query_matches_official_including_edges(synth_dir: Path) -> None:
    cm = HDMap(synth_dir)["PIT"]
    # integer lattice: with integer radii almost every query touches some box edge exactly
    g = np.arange(-12.0, 62.0, 1.0)
    pts = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    for r in (0.0, 1.0, 2.0, 3.0, 7.0, 0.5):
        check_queries(cm, pts, r, slow=True)
    # edges placed exactly: x = box edge -/+ r for every box and side
    edges = []
    for bx0, by0, bx1, by1 in cm.bboxes:
        for ex, ey in ((bx0 - 3.0, by0), (bx1 + 3.0, by1), (bx0, by1 + 3.0), (bx1, by0 - 3.0), (bx1 + 3.0, by1 + 3.0)):
            edges.append((ex, ey))
    check_queries(cm, np.array(edges), 3.0, slow=True)
    rng = np.random.default_rng(0)
    check_queries(cm, rng.uniform(-30, 80, size=(500, 2)), 4.3, slow=True)
    # degenerate: huge / zero / negative radius, NaN and infinite points
    check_queries(cm, np.array([[20.0, 15.0], [1e9, 1e9]]), 1e12, slow=True)
    q, r = cm.lane_rows_in_boxes(np.array([[20.0, 15.0]]), -1.0)
    assert len(q) == 0 and len(r) == 0
    q, _ = cm.lane_rows_in_boxes(np.array([[np.nan, 15.0], [np.inf, 0.0], [20.0, 15.0]]), 5.0)
    assert set(q.tolist()) == {2}
    check_queries(cm, np.array([[20.0, 15.0]]), np.inf, slow=True)
    # single-point form: same lanes, table order
    np.testing.assert_array_equal(cm.lane_ids_in_xy_bbox(20.0, 12.0, 2.0),
                                  cm.lane_ids[official_box_query(cm.bboxes, 20.0, 12.0, 2.0)])


def test_synthetic_drivable_area_and_rotation(synth_dir: Path) -> None:
    cm = HDMap(synth_dir)["PIT"]
    rng = np.random.default_rng(2)
    pts = np.concatenate([
        rng.uniform(-20, 90, size=(3000, 2)),
        rng.integers(-15, 80, size=(1000, 2)) + 0.5,  # half-integers: numpy rounds half to even
        np.array([[-10.0, -5.0], [-9.0, -4.0], [69.0, 54.0], [70.0, 55.0], [np.nan, 1.0], [np.inf, 3.0]]),
    ])
    got = cm.on_drivable_area(pts)
    np.testing.assert_array_equal(got, official_raster(cm.drivable_area, cm.city_to_image, pts))
    assert got.shape == (len(pts),) and got.dtype == bool
    assert cm.on_drivable_area(pts.reshape(-1, 2, 2)).shape == (len(pts) // 2, 2)
    assert not cm.on_drivable_area(np.array([[-10.0, 0.0]]))[0]  # image column 0 is out, as officially
    # a rotated city -> image transform goes through the same float64 formula
    cm.city_to_image = np.array([[0.0, -1.0, 70.0], [1.0, 0.0, 15.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(cm.on_drivable_area(pts), official_raster(cm.drivable_area, cm.city_to_image, pts))


def test_hdmap_is_lazy_and_pickles_cheaply(synth_dir: Path) -> None:
    hd = HDMap(synth_dir)
    assert hd.available_cities() == ["PIT"]
    assert hd._cities == {}
    cm = hd["PIT"]
    assert hd.city("PIT") is cm
    blob = pickle.dumps(hd)
    assert len(blob) < 500
    again = pickle.loads(blob)
    assert again._cities == {} and again["PIT"].num_lanes == cm.num_lanes
    with pytest.raises(AdmbenchError, match="MIA"):
        hd["MIA"]
    with pytest.raises(AdmbenchError, match="unknown city"):
        hd["NYC"]
    with pytest.raises(AdmbenchError, match="map directory not found"):
        HDMap(synth_dir / "nope")


def test_cli_info_and_query(synth_dir: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(maps_cli, ["info", "--maps", str(synth_dir)])
    assert res.exit_code == 0, res.output
    assert "PIT (10314): 27 lanes" in res.output and "LEFT 1  RIGHT 1  NONE 25" in res.output
    res = runner.invoke(maps_cli, ["info", "--maps", str(synth_dir), "--json"])
    assert json.loads(res.output)["lanes"] == 27
    res = runner.invoke(maps_cli, ["query", "--maps", str(synth_dir), "--city", "PIT", "--x", "20", "--y", "12",
                                   "--radius", "2"])
    assert res.exit_code == 0, res.output
    cm = HDMap(synth_dir)["PIT"]
    expect = sorted(cm.lane_ids[official_box_query(cm.bboxes, 20.0, 12.0, 2.0)].tolist())
    assert [int(v) for v in res.output.split()] == expect


def test_cli_error_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """In process (the installed script's exit statuses are tests/test_exit_status.py's)."""
    from admbench.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_:
        main(["maps", "info", "--maps", str(tmp_path)])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1 and "no complete city" in err


def test_cli_info_refuses_a_city_missing_one_file(synth_dir: Path) -> None:
    write_synthetic_city(synth_dir, "MIA")
    lost = synth_dir / map_filenames("MIA")["table_index"]
    lost.unlink()  # PIT complete, MIA lost one file: a broken map folder, not a PIT-only one
    res = CliRunner().invoke(maps_cli, ["info", "--maps", str(synth_dir)])
    assert res.exit_code != 0 and "PIT (10314)" not in res.output
    assert isinstance(res.exception, AdmbenchError) and str(res.exception) == f"{lost}: map file not found (city MIA)"
    assert sorted(HDMap(synth_dir).present_cities()) == ["MIA", "PIT"]
    res = CliRunner().invoke(maps_cli, ["info", "--maps", str(synth_dir), "--city", "PIT"])
    assert res.exit_code == 0 and "PIT (10314)" in res.output


# ---- every rejection --------------------------------------------------------------------------------


def _sub(old: str, new: str, count: int = 1):
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, count)
    return edit


XML_BREAKS = {
    "truncated": (lambda t: t[: len(t) // 2], "malformed XML"),
    "not xml": (lambda t: "hello", "malformed XML"),
    "unknown root child": (_sub("<way ", "<relation id=\"1\" />\n<way "), "unknown element <relation>"),
    "unknown way child": (_sub("<nd ref=\"0\" />", "<nd ref=\"0\" /><lane />"), "unexpected <lane>"),
    "v before k": (_sub('<tag k="turn_direction" v="NONE" />', '<tag v="NONE" k="turn_direction" />'),
                   "without attributes k then v"),
    "missing tag": (_sub('<tag k="is_intersection" v="False" />', ""), "lacks the required tag 'is_intersection'"),
    "duplicate tag": (_sub('<tag k="is_intersection" v="False" />',
                           '<tag k="is_intersection" v="False" /><tag k="is_intersection" v="False" />'),
                      "more than one tag 'is_intersection'"),
    "bad turn": (_sub('v="LEFT"', 'v="STRAIGHT"'), "turn_direction='STRAIGHT'"),
    "bad bool": (_sub('<tag k="has_traffic_control" v="False" />', '<tag k="has_traffic_control" v="false" />'),
                 "has_traffic_control='false'"),
    "bad neighbour": (_sub('<tag k="l_neighbor_id" v="None" />', '<tag k="l_neighbor_id" v="left" />'),
                      "l_neighbor_id 'left' is not an integer"),
    "negative neighbour": (_sub('<tag k="l_neighbor_id" v="None" />', '<tag k="l_neighbor_id" v="-4" />'),
                           "is negative"),
    "bad successor": (_sub('k="successor" v="', 'k="successor" v="x'), "successor 'x"),
    "undefined node": (_sub('<nd ref="0" />', '<nd ref="999999" />'), "node 999999 is not defined"),
    "node after way": (lambda t: t.replace('<node id="0" x="0.0" y="0.0" />\n', "").replace(
        "</ArgoverseVectorMap>", '<node id="0" x="0.0" y="0.0" />\n</ArgoverseVectorMap>'),
        "defined after the way"),
    "one point": (lambda t: t.replace('<nd ref="1" />\n<nd ref="2" />\n', "", 1), "needs at least 2"),
    "duplicate lane": (_sub('lane_id="1001"', 'lane_id="1000"'), "lane_id 1000 appears in two ways"),
    "duplicate node": (_sub('<node id="1" ', '<node id="0" '), "node id 0 is defined twice"),
    "bad x": (_sub('x="5.0"', 'x="five"'), "node x 'five' is not a number"),
    "nan x": (_sub('x="5.0"', 'x="nan"'), "not finite"),
    "no lane id": (_sub('<way lane_id="1000">', "<way>"), "no lane_id"),
    "nd without ref": (_sub('<nd ref="0" />', '<nd id="0" />'), "first attribute is not 'ref'"),
    "node without y": (_sub('<node id="1" x="5.0" y="0.0" />', '<node id="1" x="5.0" />'), "lacks attribute"),
    "no ways": (lambda t: t[: t.index("<way")] + "</ArgoverseVectorMap>\n", "no <way>"),
}


@pytest.mark.parametrize("case", sorted(XML_BREAKS))
def test_malformed_xml_is_rejected(synth_dir: Path, case: str) -> None:
    edit, message = XML_BREAKS[case]
    path = synth_dir / map_filenames("PIT")["vector_map"]
    path.write_text(edit(path.read_text()))
    with pytest.raises(AdmbenchError) as err:
        load_city(synth_dir, "PIT")
    assert path.name in str(err.value) and message in str(err.value)


def test_attribute_order_and_extras_are_accepted(synth_dir: Path) -> None:
    """Nodes with y, x, id order and a height, extra tag keys and comments read the same."""
    import re

    path = synth_dir / map_filenames("PIT")["vector_map"]
    before = load_city(synth_dir, "PIT")
    text = re.sub(r'<node id="(\d+)" x="([^"]*)" y="([^"]*)" />', r'<node y="\3" height="1.5" x="\2" id="\1" />',
                  path.read_text())
    text = text.replace('<tag k="turn_direction"', '<!-- c --><tag k="city_note" v="x" /><tag k="turn_direction"')
    path.write_text(text)
    after = load_city(synth_dir, "PIT")
    np.testing.assert_array_equal(after.centerline_points, before.centerline_points)
    np.testing.assert_array_equal(after.turn_directions, before.turn_directions)


# ---- other layouts of the same XML (what the official files never hold, and the reader still takes) ---


OTHER_LAYOUTS = {
    "attribute order": _sub('<node id="1" x="5.0" y="0.0" />', '<node x="5.0" id="1" y="0.0" />'),
    "extra attribute": _sub('<node id="1" x="5.0" y="0.0" />', '<node id="1" x="5.0" y="0.0" height="2" />'),
    "comment": _sub('<tag k="turn_direction"', '<!-- <node id="77" x="1" y="1" /> --><tag k="turn_direction"'),
    "character reference": _sub('x="5.0"', 'x="&#53;.0"'),
    "CDATA": _sub("<way ", "<![CDATA[ <nd ref='1'/> ]]><way "),
    "not self-closing": _sub('<node id="1" x="5.0" y="0.0" />', '<node id="1" x="5.0" y="0.0"></node>'),
    "tab in a value": _sub('k="turn_direction" v="NONE"', 'k="turn_direction" v="\tNONE"'),
    "way with a second attribute": _sub('<way lane_id="1000">', '<way lane_id="1000" kind="x">'),
    "node inside a way": _sub('<nd ref="0" />', '<nd ref="0" /><node id="424242" x="1" y="1" />'),
    "tag outside a way": _sub("<way ", '<tag k="a" v="b" />\n<way '),
    "processing instruction": _sub("<way ", "<?admbench note?><way "),
    "junk after the root": lambda t: t + "<extra/>",
}


# the layouts that still describe the same lanes (the rest are refused, naming the file)
SAME_LANES = {"attribute order", "extra attribute", "comment", "character reference", "CDATA", "not self-closing",
              "way with a second attribute", "processing instruction"}


@pytest.mark.parametrize("case", sorted(OTHER_LAYOUTS))
def test_other_layouts_read_to_the_same_lanes_or_are_refused(synth_dir: Path, case: str) -> None:
    """expat's pass reads any well-formed layout of the same elements to the same arrays; an element out
    of place is one error naming the file."""
    from admbench.maps import argoverse1_xml

    path = synth_dir / map_filenames("PIT")["vector_map"]
    expected = argoverse1_xml.read_vector_map(path)
    path.write_text(OTHER_LAYOUTS[case](path.read_text()))
    if case not in SAME_LANES:
        with pytest.raises(AdmbenchError) as err:
            argoverse1_xml.read_vector_map(path)
        assert str(err.value).startswith(f"{path}: "), err.value
        return
    got = argoverse1_xml.read_vector_map(path)
    for name in ("lane_ids", "centerline_ptr", "centerline_points", "turn_directions", "successor_ids"):
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name))


def _json_edit(fn):
    def edit(p: Path) -> None:
        doc = json.loads(p.read_text())
        p.write_text(json.dumps(fn(doc)))
    return edit


def _npy_edit(fn):
    def edit(p: Path) -> None:
        np.save(p, fn(np.load(p)))
    return edit


FILE_BREAKS = {
    "json not json": ("table_index", lambda p: p.write_text("{oops"), "not valid JSON"),
    "json list": ("table_index", lambda p: p.write_text("[1, 2]"), "expected a JSON object"),
    "json short": ("table_index", _json_edit(lambda d: {k: v for k, v in d.items() if k != "3"}),
                   "has 26 entries but the bbox table has 27 rows"),
    "json key": ("table_index", _json_edit(lambda d: {("x" if k == "3" else k): v for k, v in d.items()}),
                 "no entry for row 3"),
    "json unknown lane": ("table_index", _json_edit(lambda d: d | {"0": 4242}), "lane id 4242 is not in"),
    "json duplicate lane": ("table_index", _json_edit(lambda d: d | {"0": d["1"]}), "has more than one row"),
    "json string id": ("table_index", _json_edit(lambda d: d | {"0": str(d["0"])}), "is not a non-negative integer"),
    "bbox shape": ("bbox_table", _npy_edit(lambda a: a[:, :3]), "expected a numeric (L, 4) array"),
    "bbox rows": ("bbox_table", _npy_edit(lambda a: a[:-1]), "has 26 rows but"),
    "bbox nan": ("bbox_table", _npy_edit(lambda a: np.where(np.arange(a.size).reshape(a.shape) == 5, np.nan, a)),
                 "row 1 is not finite"),
    "bbox inverted": ("bbox_table", _npy_edit(lambda a: a[:, [2, 1, 0, 3]]), "min > max"),
    "bbox pickle": ("bbox_table", lambda p: np.save(p, np.array([{"a": 1}], dtype=object)), "not a numeric .npy"),
    "bbox garbage": ("bbox_table", lambda p: p.write_bytes(b"\x93NUMPY garbage"), "not a readable .npy"),
    "da float": ("driveable_area", _npy_edit(lambda a: a.astype(np.float64)), "2-D uint8 raster"),
    "da 3d": ("driveable_area", _npy_edit(lambda a: a[None]), "2-D uint8 raster"),
    "se2 shape": ("city_se2", _npy_edit(lambda a: a[:2]), "finite 3x3 matrix"),
    "ground shape": ("ground_height", _npy_edit(lambda a: a[:-1]), "drivable-area shape"),
    "ground truncated": ("ground_height", lambda p: p.write_bytes(p.read_bytes()[:100]), "not a readable .npy"),
}


@pytest.mark.parametrize("case", sorted(FILE_BREAKS))
def test_malformed_side_files_are_rejected(synth_dir: Path, case: str) -> None:
    kind, edit, message = FILE_BREAKS[case]
    path = synth_dir / map_filenames("PIT")[kind]
    edit(path)
    with pytest.raises(AdmbenchError) as err:
        load_city(synth_dir, "PIT")
    assert path.name in str(err.value) and message in str(err.value)


@pytest.mark.parametrize("kind", hdmap.MAP_FILE_KINDS)
def test_missing_file_is_named(synth_dir: Path, kind: str) -> None:
    path = synth_dir / map_filenames("PIT")[kind]
    path.unlink()
    hd = HDMap(synth_dir)
    assert hd.available_cities() == []
    with pytest.raises(AdmbenchError, match="map file not found") as err:
        hd["PIT"]
    assert path.name in str(err.value)


def test_file_names() -> None:
    assert CITY_IDS == {"PIT": 10314, "MIA": 10316}
    assert set(map_filenames("MIA").values()) == {
        "pruned_argoverse_MIA_10316_vector_map.xml", "MIA_10316_halluc_bbox_table.npy",
        "MIA_10316_tableidx_to_laneid_map.json", "MIA_10316_driveable_area_mat_2019_05_28.npy",
        "MIA_10316_npyimage_to_city_se2_2019_05_28.npy", "MIA_10316_ground_height_mat_2019_05_28.npy"}
    with pytest.raises(AdmbenchError, match="unknown city"):
        map_filenames("NYC")


# ---- the real map (data pack README: counts table and "Checks done") --------------------------


README_COUNTS = {
    "PIT": dict(lanes=4952, with_successor=4748, with_predecessor=4738, successor_links=5829, turn_left=581,
                turn_right=617, turn_none=3754, intersections=1942, traffic_control=1942,
                with_left_neighbor=1150, with_right_neighbor=1091, nodes=43409, drivable_pixels=329391,
                raster_shape=[3125, 4440]),
    "MIA": dict(lanes=12574, with_successor=12350, with_predecessor=12313, successor_links=14238, turn_left=1028,
                turn_right=1061, turn_none=10485, intersections=3433, traffic_control=3433,
                with_left_neighbor=3217, with_right_neighbor=3058, nodes=110788, drivable_pixels=772325,
                raster_shape=[3856, 1664]),
}


@pytest.fixture(scope="module")
def real_map(real_maps: Path) -> HDMap:
    hd = HDMap(real_maps)
    t0 = time.perf_counter()
    hd["MIA"]
    seconds = time.perf_counter() - t0
    # reported, not asserted: speed goals are met in `admbench maps bench`, and a wall clock fails
    # a test on a loaded machine (24 s seen at load 15 on the 2-core VM)
    log.warning("real MIA map (12,574 lanes) loaded in %.2f s", seconds)
    hd["PIT"]
    return hd


@pytest.mark.realdata
@pytest.mark.parametrize("city", ["PIT", "MIA"])
def test_real_counts_match_readme(real_map: HDMap, city: str) -> None:
    s = city_summary(real_map[city])
    assert {k: s[k] for k in README_COUNTS[city]} == README_COUNTS[city]


@pytest.mark.realdata
def test_real_first_pit_way(real_map: HDMap) -> None:
    cm = real_map["PIT"]
    row = int(cm.row_of(9604854))
    assert row == 0
    assert cm.turn_directions[row] == hdmap.TURN_NONE and not cm.is_intersections[row]
    assert cm.l_neighbors[row] == -1 and cm.r_neighbors[row] == -1
    assert cm.predecessors(row).tolist() == [9608794, 9609069, 9609147] and cm.successors(row).size == 0
    line = cm.centerline(row)
    assert line.shape == (10, 2) and line[0].tolist() == [3168.066310258233, 1674.663991981186]


@pytest.mark.realdata
@pytest.mark.parametrize("city", ["PIT", "MIA"])
def test_real_box_query_matches_official(real_map: HDMap, city: str) -> None:
    cm = real_map[city]
    rng = np.random.default_rng(7)
    rows = rng.integers(0, cm.num_lanes, 1500)
    near = cm.centerline_points[cm.centerline_ptr[rows]] + rng.normal(0, 20, (1500, 2))
    lo, hi = cm.bboxes[:, :2].min(0) - 100, cm.bboxes[:, 2:].max(0) + 100
    anywhere = rng.uniform(lo, hi, (500, 2))
    b = cm.bboxes[rows[:300]]
    on_edges = np.concatenate([b[:, [0, 1]] - [50.0, 0.0], b[:, [2, 3]] + [50.0, 0.0], b[:, [0, 3]] + [0.0, 50.0]])
    pts = np.concatenate([near, anywhere, on_edges])
    assert check_queries(cm, pts, 50.0) > 0
    check_queries(cm, near[:300], 5.0)
    check_queries(cm, near[:50], 3000.0)


@pytest.mark.realdata
@pytest.mark.parametrize("city", ["PIT", "MIA"])
def test_real_drivable_area(real_map: HDMap, city: str) -> None:
    cm = real_map[city]
    # the README: every lane point is on the drivable area
    assert cm.on_drivable_area(cm.centerline_points).all()
    rng = np.random.default_rng(3)
    lo, hi = cm.bboxes[:, :2].min(0) - 150, cm.bboxes[:, 2:].max(0) + 150
    pts = rng.uniform(lo, hi, (4000, 2))
    np.testing.assert_array_equal(cm.on_drivable_area(pts), official_raster(cm.drivable_area, cm.city_to_image, pts))


@pytest.mark.realdata
def test_real_cli_query(real_maps: Path) -> None:
    res = CliRunner().invoke(maps_cli, ["query", "--maps", str(real_maps), "--city", "PIT", "--x", "3168",
                                        "--y", "1674", "--radius", "10"])
    assert res.exit_code == 0
    ids = [int(v) for v in res.output.split()]
    assert 9604854 in ids and ids == sorted(ids)


# ---- cross-check with the synthetic city generator (another module; skipped until it is there) ----


def test_synthetic_generator_map_reads_and_queries_exactly(tmp_path: Path) -> None:
    network = pytest.importorskip("admbench.datasets.synth.network")
    mapfiles = pytest.importorskip("admbench.datasets.synth.mapfiles")
    if not (hasattr(network, "build_network") and hasattr(mapfiles, "write_map_files")):
        pytest.skip("synthetic map writer not available")
    mapfiles.write_map_files(network.build_network("MIA"), tmp_path)
    cm = HDMap(tmp_path)["MIA"]
    assert cm.num_lanes > 0 and cm.on_drivable_area(cm.centerline_points).all()
    rng = np.random.default_rng(11)
    rows = rng.integers(0, cm.num_lanes, 400)
    pts = np.concatenate([cm.centerline_points[cm.centerline_ptr[rows]] + rng.normal(0, 10, (400, 2)),
                          cm.bboxes[rows[:100], :2] - 50.0, cm.bboxes[rows[:100], 2:] + 50.0])
    assert check_queries(cm, pts, 50.0) > 0
    np.testing.assert_array_equal(cm.on_drivable_area(pts), official_raster(cm.drivable_area, cm.city_to_image, pts))


def test_bench_report_runs(synth_dir: Path) -> None:
    res = CliRunner().invoke(maps_cli, ["bench", "--maps", str(synth_dir), "--city", "PIT", "--radius", "5", "--quick"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("machine:") and any("lane_rows_in_boxes  30 points" in ln for ln in lines)
