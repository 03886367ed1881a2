"""The AV2 scenario reader: equal to av2's loader on the real scenarios, one clear line per defect."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from admbench.datasets.argoverse2.layout import scenario_files, split_folders
from admbench.datasets.argoverse2.scenario import read_av2_scenario
from admbench.errors import AdmbenchError
from admbench.scene.contract import TRACK_CATEGORIES
from admbench.scene.spec import ARGOVERSE2
from tests.av2_support import real_av2_root, real_cases

CASES = real_cases()


@pytest.mark.parametrize(("split", "folder"), CASES, ids=[f"{s}-{f.name[:8]}" for s, f in CASES])
def test_equal_to_av2_loader(split: str, folder: Path) -> None:
    """Every field of av2's ArgoverseScenario, track by track and state by state."""
    ser = pytest.importorskip("av2.datasets.motion_forecasting.scenario_serialization")
    files = scenario_files(folder, split)
    ours = read_av2_scenario(files.scenario, split=split)
    ref = ser.load_argoverse_scenario_parquet(files.scenario)
    assert ours.scenario_id == ref.scenario_id
    assert ours.city == ref.city_name
    assert ours.track_ids[ours.focal_index] == ref.focal_track_id
    assert ours.map_id == (None if ref.map_id is None else int(ref.map_id))
    assert ours.slice_id == ref.slice_id
    np.testing.assert_array_equal(ours.timestamps_ns, ref.timestamps_ns)
    assert sorted(ours.track_ids) == sorted(t.track_id for t in ref.tracks)
    index = {tid: i for i, tid in enumerate(ours.track_ids)}
    for track in ref.tracks:
        i = index[track.track_id]
        assert ARGOVERSE2.object_types[ours.object_types[i]] == track.object_type.value
        assert int(ours.categories[i]) == track.category.value
        steps = np.array([s.timestep for s in track.object_states])
        np.testing.assert_array_equal(np.flatnonzero(ours.valid[i]), steps)
        np.testing.assert_array_equal(ours.positions[i, steps], np.array([s.position for s in track.object_states]))
        np.testing.assert_array_equal(ours.velocities[i, steps], np.array([s.velocity for s in track.object_states]))
        np.testing.assert_array_equal(ours.headings[i, steps], np.array([s.heading for s in track.object_states]))
        np.testing.assert_array_equal(ours.observed[i, steps], np.array([s.observed for s in track.object_states]))
    assert ours.track_ids[ours.av_index] == "AV"
    # tracks with a row in the observed window come first
    seen = ours.valid[:, : ARGOVERSE2.num_history].any(axis=1)
    assert seen[: ours.num_observed].all() and not seen[ours.num_observed :].any()


def test_real_layout_and_categories() -> None:
    root = real_av2_root()
    for split in ("train", "val", "test", "sample"):
        (files,) = split_folders(root, split)
        s = read_av2_scenario(files.scenario, split=split)
        assert s.positions.shape[1] == (50 if split == "test" else 110)
        assert s.categories[s.focal_index] == TRACK_CATEGORIES.index("focal")
        assert s.valid[s.focal_index].all()
        assert s.scored[s.focal_index]


# ---- rejections, each one line naming the file ---------------------------------------------------


def _real_table() -> tuple[pa.Table, str]:
    root = real_av2_root()
    (files,) = split_folders(root, "train")
    return pq.read_table(files.scenario), files.scenario_id


def _write(tmp_path: Path, table: pa.Table, sid: str) -> Path:
    path = tmp_path / f"scenario_{sid}.parquet"
    pq.write_table(table, path)
    return path


def _replace(table: pa.Table, col: str, values) -> pa.Table:
    return table.set_column(table.schema.get_field_index(col), col, values)


def _defects():
    def drop(t):
        return t.drop_columns(["heading"]), "missing column(s) heading"

    def extra(t):
        return t.append_column("speed", pa.array(np.zeros(t.num_rows))), "unexpected column(s) speed"

    def wrong_type(t):
        return _replace(t, "timestep", pc.cast(t.column("timestep"), pa.int32())), "column timestep has type int32"

    def null(t):
        xs = t.column("position_x").to_pylist()
        xs[5] = None
        return _replace(t, "position_x", pa.array(xs, pa.float64())), "row 5: column position_x is null"

    def no_focal(t):
        cat = pc.if_else(pc.equal(t.column("object_category"), 3), 2, t.column("object_category"))
        return _replace(t, "object_category", cat), "no focal track(s)"

    def unobserved_focal(t):  # a focal track with future rows only: no history to forecast from
        keep = pc.invert(pc.and_(pc.equal(t.column("track_id"), t.column("focal_track_id")),
                                 pc.less(t.column("timestep"), 50)))
        return t.filter(keep), "has no row in the observed window"

    def wrong_id(t):
        return _replace(t, "scenario_id", pa.array(["other"] * t.num_rows)), "does not match the file name"

    def unknown_type(t):
        ot = pc.if_else(pc.equal(t.column("track_id"), "AV"), "spaceship", t.column("object_type"))
        return _replace(t, "object_type", ot), "unknown object_type 'spaceship'"

    def duplicate(t):
        return pa.concat_tables([t, t.slice(3, 1)]), "has two rows at timestep"

    def nan(t):
        hs = t.column("heading").to_numpy().copy()
        hs[7] = np.nan
        return _replace(t, "heading", pa.array(hs)), "row 7: column heading is nan (not finite)"

    def bad_category(t):
        cat = pc.if_else(pc.equal(t.column("track_id"), "AV"), 7, t.column("object_category"))
        return _replace(t, "object_category", cat), "object_category 7 outside 0..3"

    def two_cities(t):  # a constant column read as a dictionary of two values
        city = pc.if_else(pc.equal(t.column("track_id"), "AV"), "miami", t.column("city"))
        return _replace(t, "city", city), "column city is not constant"

    def no_city(t):  # a column the reader asks for as a dictionary is missing
        return t.drop_columns(["city"]), "missing column(s) city"

    return [drop, extra, wrong_type, null, no_focal, unobserved_focal, wrong_id, unknown_type, duplicate, nan, bad_category,
            two_cities, no_city]


def test_dictionary_columns_read_as_strings(tmp_path: Path) -> None:
    """String columns stored as dictionaries (pandas categoricals), the per-scenario constants among
    them, one with a dictionary value no row uses: read as the plain file is."""
    table, sid = _real_table()
    plain = read_av2_scenario(_write(tmp_path, table, sid), split="train")
    coded = table
    for col in ("city", "object_type", "focal_track_id"):
        coded = _replace(coded, col, pc.dictionary_encode(table.column(col)))
    city = coded.column("city").chunk(0)
    unused = pa.DictionaryArray.from_arrays(pc.add(city.indices, 1), pa.array(["miami"] + city.dictionary.to_pylist()))
    coded = _replace(coded, "city", unused)
    (tmp_path / "coded").mkdir()
    path = _write(tmp_path / "coded", coded, sid)
    assert pa.types.is_dictionary(pq.read_schema(path).field("object_type").type)
    ours = read_av2_scenario(path, split="train")
    for field in ("scenario_id", "city", "track_ids", "focal_index", "num_observed"):
        assert getattr(ours, field) == getattr(plain, field), field
    for field in ("object_types", "categories", "positions", "valid"):
        np.testing.assert_array_equal(getattr(ours, field), getattr(plain, field))


@pytest.mark.parametrize("defect", _defects(), ids=lambda f: f.__name__)
def test_rejections_name_the_file(tmp_path: Path, defect) -> None:
    table, sid = _real_table()
    bad, message = defect(table)
    path = _write(tmp_path, bad, sid)
    with pytest.raises(AdmbenchError) as err:
        read_av2_scenario(path, split="train")
    text = str(err.value)
    assert text.startswith(str(path)) and message in text and "\n" not in text


def test_not_parquet_and_bad_names(tmp_path: Path) -> None:
    path = tmp_path / "scenario_abc.parquet"
    path.write_bytes(b"not parquet at all")
    with pytest.raises(AdmbenchError, match="not a readable Parquet file"):
        read_av2_scenario(path)
    with pytest.raises(AdmbenchError, match="not an AV2 scenario file name"):
        read_av2_scenario(tmp_path / "abc.parquet")
    with pytest.raises(AdmbenchError, match="unknown split"):
        read_av2_scenario(path, split="dev")


def test_folder_checks(tmp_path: Path) -> None:
    table, sid = _real_table()
    folder = tmp_path / "train" / sid
    folder.mkdir(parents=True)
    pq.write_table(table, folder / f"scenario_{sid}.parquet")
    with pytest.raises(AdmbenchError, match="map file log_map_archive_.* missing"):
        split_folders(tmp_path, "train")
    (folder / "log_map_archive_other.json").write_text("{}")
    with pytest.raises(AdmbenchError, match="ids do not match the folder"):
        split_folders(tmp_path, "train")
    with pytest.raises(AdmbenchError, match="split folder not found"):
        split_folders(tmp_path, "val")


def test_test_split_has_observed_window_only(tmp_path: Path) -> None:
    table, sid = _real_table()
    path = _write(tmp_path, table, sid)
    with pytest.raises(AdmbenchError, match="timestep 50 outside"):
        read_av2_scenario(path, split="test")
    obs = table.filter(pc.less(table.column("timestep"), 50))
    s = read_av2_scenario(_write(tmp_path, obs, sid), split="test")
    assert s.positions.shape[1] == 50 and len(s.timestamps_ns) == 110
