"""Physical bounds and size caps (admbench.scene.limits): absurd but finite values and oversized
inputs are refused where they are read, in one line naming the file (and the row), and the real
data lies far inside every bound."""

from __future__ import annotations

import dataclasses
import json
import os
import tarfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from admbench.datasets.argoverse1.csv_reader import read_scenario
from admbench.datasets.argoverse2.layout import scenario_files, split_folders
from admbench.datasets.argoverse2.scenario import read_av2_scenario
from admbench.errors import AdmbenchError
from admbench.maps.argoverse2_archive import MAX_MAP_BYTES, read_av2_map
from admbench.scene import limits
from tests.av2_support import real_av2_root
from tests.helpers.scenes import framed_scenes
from tests.test_csv_reader import OTHER, rows_0csv_like, to_csv


def _one_line(err: pytest.ExceptionInfo, *needles: str) -> str:
    text = str(err.value)
    assert "\n" not in text, text
    for needle in needles:
        assert needle in text, text
    return text


# ---- Argoverse 1 CSVs ----------------------------------------------------------------------------


def _with(rows, index: int, column: int, value: str):
    rows = list(rows)
    row = list(rows[index])
    row[column] = value
    rows[index] = tuple(row)
    return rows


@pytest.mark.parametrize("value", ["1e300", "-1e300", "100000.5", "-3e5"])
def test_av1_coordinate_outside_the_city_frame_is_refused(value: str) -> None:
    rows = _with(rows_0csv_like(), 40, 3, value)  # line 42: X of one OTHERS row
    with pytest.raises(AdmbenchError) as err:
        read_scenario(to_csv(rows), name="12.csv", split="train")
    _one_line(err, "12.csv: line 42: X", value, "outside the city frame", "100000 m")


def test_av1_coordinate_at_the_bound_is_accepted() -> None:
    rows = _with(rows_0csv_like(), 1, 4, "99999.0")  # the OTHERS track's first row: next step is far
    rows = [r for r in rows if not (r[1] == OTHER and r[0] == "1")]  # so no jump between valid steps
    scene = read_scenario(to_csv(rows), name="12.csv", split="train")
    assert scene.positions.max() == 99999.0


def test_av1_step_to_step_jump_is_refused() -> None:
    rows = _with(rows_0csv_like(), 3 * 30 + 1, 3, "650")  # OTHERS at step 30: x 145 -> 650 -> 155
    with pytest.raises(AdmbenchError) as err:
        read_scenario(to_csv(rows), name="7.csv", split="train")
    _one_line(err, "7.csv: line 93: track", OTHER, "moves 505.0 m in one timestep", "at most 100 m")


def test_av1_rows_per_scenario_are_capped_before_parsing() -> None:
    most = limits.max_rows(50)
    line = f"1,{OTHER},OTHERS,1,1,MIA\n".encode()
    data = to_csv(rows_0csv_like()) + line * (most + 1 - 150)
    with pytest.raises(AdmbenchError) as err:
        read_scenario(data, name="3.csv", split="train")
    _one_line(err, f"3.csv: {most + 1} data rows, more than a scenario holds ({most}")


def test_av1_tracks_per_scenario_are_capped() -> None:
    rows = rows_0csv_like() + [("0", f"track-{i}", "OTHERS", "1", "1", "MIA") for i in range(limits.MAX_TRACKS)]
    with pytest.raises(AdmbenchError) as err:
        read_scenario(to_csv(rows), name="3.csv", split="train")
    _one_line(err, f"{limits.MAX_TRACKS + 3} tracks, more than a scenario holds ({limits.MAX_TRACKS})")
    assert read_scenario(to_csv(rows[:-3]), name="3.csv", split="train").positions.shape[0] == limits.MAX_TRACKS


def test_real_av1_scenes_lie_far_inside_the_bounds(real_root: Path) -> None:
    """The bounds are at least five times the maxima of the real val scenes (docs/reliability.md)."""
    coord = jump = 0.0
    rows = tracks = 0
    with tarfile.open(real_root / "forecasting_val_mini.tar.gz", "r:gz") as tf:
        for member in tf:
            if not member.isfile():
                continue
            s = read_scenario(tf.extractfile(member).read(), name=member.name, split="val", seq_id=0)
            both = s.valid[:, 1:] & s.valid[:, :-1]
            coord = max(coord, float(np.abs(s.positions[s.valid]).max()))
            jump = max(jump, float(np.linalg.norm(np.diff(s.positions, axis=1), axis=-1)[both].max()))
            rows, tracks = max(rows, int(s.valid.sum())), max(tracks, len(s.track_ids))
    assert 5 * coord < limits.MAX_CITY_COORD and 5 * jump < limits.MAX_STEP_JUMP
    assert 5 * rows < limits.max_rows(50) and 5 * tracks < limits.MAX_TRACKS


# ---- Argoverse 2 scenarios -----------------------------------------------------------------------


def _real_av2(tmp_path: Path) -> tuple[pa.Table, str, Path]:
    (files,) = split_folders(real_av2_root(), "train")
    return pq.read_table(files.scenario), files.scenario_id, files.map


def _set(table: pa.Table, col: str, row: int, value: float) -> pa.Table:
    values = table.column(col).to_numpy().copy()
    values[row] = value
    return table.set_column(table.schema.get_field_index(col), col, pa.array(values))


@pytest.mark.parametrize(("col", "value", "needle"), [
    ("position_x", 1e300, "row 9: position_x 1e+300 is beyond the physical bound (|position_x| <= 100000 m)"),
    ("position_y", -2e5, "row 9: position_y -200000.0 is beyond the physical bound"),
    ("velocity_y", 1e4, "row 9: speed (velocity_x, velocity_y) "),
    ("heading", 1e6, "row 9: heading 1000000.0 is beyond the physical bound (|heading| <= 6.28319 rad)"),
])
def test_av2_absurd_values_are_refused_naming_row_and_value(tmp_path: Path, col: str, value: float,
                                                            needle: str) -> None:
    table, sid, _ = _real_av2(tmp_path)
    path = tmp_path / f"scenario_{sid}.parquet"
    pq.write_table(_set(table, col, 9, value), path)
    with pytest.raises(AdmbenchError) as err:
        read_av2_scenario(path, split="train")
    assert _one_line(err, needle).startswith(f"{path}: ")


def test_av2_step_to_step_jump_is_refused(tmp_path: Path) -> None:
    table, sid, _ = _real_av2(tmp_path)
    x = table.column("position_x").to_numpy()
    path = tmp_path / f"scenario_{sid}.parquet"
    pq.write_table(_set(table, "position_x", 9, x[9] + 300.0), path)
    with pytest.raises(AdmbenchError) as err:
        read_av2_scenario(path, split="train")
    _one_line(err, "m in one timestep (at most 100 m: not a physical motion)")


def test_av2_rows_per_scenario_are_refused_from_the_footer(tmp_path: Path) -> None:
    table, sid, _ = _real_av2(tmp_path)
    most = limits.max_rows(110)
    big = pa.concat_tables([table] * (most // table.num_rows + 1))
    path = tmp_path / f"scenario_{sid}.parquet"
    pq.write_table(big, path)
    with pytest.raises(AdmbenchError) as err:
        read_av2_scenario(path, split="train")
    _one_line(err, f"{big.num_rows} rows, more than a scenario holds ({most}")


def test_av2_tracks_per_scenario_are_capped(tmp_path: Path) -> None:
    table, sid, _ = _real_av2(tmp_path)
    one = table.filter(pc.equal(table.column("track_id"), "AV")).slice(0, 1)
    extra = pa.concat_tables([one] * limits.MAX_TRACKS)
    extra = extra.set_column(extra.schema.get_field_index("track_id"), "track_id",
                             pa.array([f"extra-{i}" for i in range(limits.MAX_TRACKS)]))
    path = tmp_path / f"scenario_{sid}.parquet"
    pq.write_table(pa.concat_tables([table, extra]), path)
    with pytest.raises(AdmbenchError) as err:
        read_av2_scenario(path, split="train")
    _one_line(err, f"tracks, more than a scenario holds ({limits.MAX_TRACKS})")


def test_av2_map_archive_is_capped_by_its_size(tmp_path: Path) -> None:
    path = tmp_path / "log_map_archive_x.json"
    with open(path, "wb") as fh:
        fh.truncate(MAX_MAP_BYTES + 1)  # sparse: refused by its size, never read
    with pytest.raises(AdmbenchError) as err:
        read_av2_map(path)
    _one_line(err, f"file holds {MAX_MAP_BYTES + 1} bytes, more than an AV2 map archive can")


def test_av2_map_lanes_are_capped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _, _, archive = _real_av2(tmp_path)
    assert read_av2_map(archive).num_lanes > 10
    monkeypatch.setattr("admbench.maps.argoverse2_archive.MAX_AV2_MAP_LANES", 10)
    with pytest.raises(AdmbenchError) as err:
        read_av2_map(archive)
    _one_line(err, "lane segments, more than a scenario map holds (10)")


# ---- Argoverse 2 folders: no symbolic link out -----------------------------------------------------


def _scenario_copy(tmp_path: Path) -> tuple[Path, str, Path]:
    table, sid, archive = _real_av2(tmp_path)
    folder = tmp_path / "root" / "train" / sid
    folder.mkdir(parents=True)
    pq.write_table(table, folder / f"scenario_{sid}.parquet")
    (folder / archive.name).write_bytes(archive.read_bytes())
    return folder, sid, archive


def test_av2_map_archive_linked_out_is_refused_unread(tmp_path: Path) -> None:
    folder, sid, _ = _scenario_copy(tmp_path)
    secret = tmp_path / "passwd"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\n")
    archive = folder / f"log_map_archive_{sid}.json"
    archive.unlink()
    archive.symlink_to(secret)
    for call in (lambda: split_folders(tmp_path / "root", "train"), lambda: read_av2_map(archive)):
        with pytest.raises(AdmbenchError) as err:
            call()
        assert "root:" not in _one_line(err, "is a symbolic link, not a regular file")


def test_av2_scenario_file_linked_is_refused(tmp_path: Path) -> None:
    folder, sid, _ = _scenario_copy(tmp_path)
    parquet = folder / f"scenario_{sid}.parquet"
    moved = tmp_path / parquet.name
    parquet.rename(moved)
    parquet.symlink_to(moved)
    with pytest.raises(AdmbenchError) as err:
        scenario_files(folder, "train")
    _one_line(err, f"{parquet}: is a symbolic link")
    with pytest.raises(AdmbenchError) as err:
        read_av2_scenario(parquet, split="train")
    _one_line(err, f"{parquet}: is a symbolic link")


def test_av2_scenario_folder_linked_out_of_the_split_is_refused(tmp_path: Path) -> None:
    folder, sid, _ = _scenario_copy(tmp_path)
    outside = tmp_path / "elsewhere" / sid
    outside.parent.mkdir()
    folder.rename(outside)
    folder.symlink_to(outside)
    with pytest.raises(AdmbenchError) as err:
        split_folders(tmp_path / "root", "train")
    _one_line(err, "is a symbolic link that leaves")
    # a root or split folder that is itself a link is the user's choice, and is read
    os.unlink(folder)
    outside.rename(folder)
    (tmp_path / "alias").symlink_to(tmp_path / "root")
    assert [f.scenario_id for f in split_folders(tmp_path / "alias", "train")] == [sid]


# ---- Argoverse 1 map files: capped by size before they are read ----------------------------------


@pytest.mark.parametrize(("kind", "cap"), [("vector_map", "MAX_VECTOR_MAP_BYTES"), ("bbox_table", "MAX_NPY_BYTES"),
                                           ("table_index", "MAX_TABLE_INDEX_BYTES")])
def test_av1_map_files_are_capped_by_size(tmp_path: Path, real_maps: Path, kind: str, cap: str) -> None:
    from admbench.maps import argoverse1_xml, hdmap, map_files

    limit = getattr(argoverse1_xml if kind == "vector_map" else map_files, cap)
    for name in hdmap.map_filenames("PIT").values():
        (tmp_path / name).symlink_to(real_maps / name)  # AV1 map folders may link their files
    target = tmp_path / hdmap.map_filenames("PIT")[kind]
    target.unlink()
    with open(target, "wb") as fh:
        fh.truncate(limit + 1)
    with pytest.raises(AdmbenchError) as err:
        hdmap.load_city(tmp_path, "PIT")
    _one_line(err, f"{target}: file holds {limit + 1} bytes, more than")


# ---- map coordinates: inside the city frame (the lane grid spans every point) ----------------------


def test_av2_map_point_outside_the_city_frame_is_refused(tmp_path: Path) -> None:
    _, _, archive = _real_av2(tmp_path)
    doc = json.loads(archive.read_text())
    lane = next(iter(doc["lane_segments"].values()))
    lane["centerline"][0]["x"] = 1e300
    path = tmp_path / archive.name
    path.write_text(json.dumps(doc))
    with pytest.raises(AdmbenchError) as err:
        read_av2_map(path)
    _one_line(err, f"{path}: lane {lane['id']}: a point lies outside the city frame (|x|, |y| <= 100000 m)")


def test_av1_map_coordinates_outside_the_city_frame_are_refused(tmp_path: Path, real_maps: Path) -> None:
    from admbench.maps import argoverse1_xml, hdmap

    names = hdmap.map_filenames("PIT")
    text = (real_maps / names["vector_map"]).read_text()
    start = text.index(' x="') + 4
    xml = tmp_path / "bad.xml"
    xml.write_text(text[:start] + "3e9" + text[text.index('"', start):])
    with pytest.raises(AdmbenchError) as err:
        argoverse1_xml.read_vector_map(xml)
    _one_line(err, f"{xml}: invalid vector map: node 0 at (3e9, ", "lies outside the city frame")
    for name in names.values():
        (tmp_path / name).symlink_to(real_maps / name)
    table = tmp_path / names["bbox_table"]
    boxes = np.load(table)
    boxes[7, 2] = 5e5
    table.unlink()
    np.save(table, boxes)
    with pytest.raises(AdmbenchError) as err:
        hdmap.load_city(tmp_path, "PIT")
    _one_line(err, f"{table}: row 7 lies outside the city frame")


# ---- framed scenes and shards --------------------------------------------------------------------


def test_scene_with_a_non_finite_or_absurd_value_is_refused() -> None:
    (scene,) = framed_scenes(1)
    scene.validate()
    x = scene.x.copy()
    x[0, 3, 1] = np.nan
    with pytest.raises(AdmbenchError) as err:
        dataclasses.replace(scene, x=x).validate()
    _one_line(err, f"scene {scene.seq_id}", "field x holds a non-finite value")
    city = scene.city_positions.copy()
    city[0, 0, 0] = 1e300
    with pytest.raises(AdmbenchError) as err:
        dataclasses.replace(scene, city_positions=city).validate()
    _one_line(err, "field city_positions leaves the city frame")


def test_scene_actor_and_lane_caps(monkeypatch: pytest.MonkeyPatch, real_root: Path, real_maps: Path) -> None:
    from admbench.maps.hdmap import HDMap
    from admbench.scene import contract, frames

    raw = read_scenario(real_root / "forecasting_sample" / "data" / "2645.csv", split="sample")
    scene = frames.build_scene(raw, HDMap(real_maps), "sample")
    assert 1 < scene.num_lanes and 1 < scene.num_actors
    monkeypatch.setattr(frames, "MAX_LANE_SEGMENTS", scene.num_lanes - 1)
    with pytest.raises(AdmbenchError) as err:
        frames.build_scene(raw, HDMap(real_maps), "sample")
    _one_line(err, f"{scene.num_lanes} lane segments within 50 m of the actors, more than a scene holds")
    monkeypatch.setattr(contract, "MAX_TRACKS", scene.num_actors - 1)
    with pytest.raises(AdmbenchError) as err:
        scene.validate()
    _one_line(err, f"{scene.num_actors} actors and {scene.num_lanes} lane segments (a scene holds at most")


def test_limits_are_stated_in_the_docs() -> None:
    doc = (Path(__file__).resolve().parents[1] / "docs" / "reliability.md").read_text()
    for value in (f"{limits.MAX_CITY_COORD:,.0f}", f"{limits.MAX_STEP_JUMP:,.0f}", f"{limits.MAX_SPEED:,.0f}",
                  f"{limits.MAX_TRACKS:,}", f"{limits.MAX_LANE_SEGMENTS:,}", f"{limits.MAX_AV2_MAP_LANES:,}"):
        assert value in doc, value
    assert "test_bounds.py" in doc
