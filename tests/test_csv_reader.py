"""The Argoverse 1 CSV reader: parsing semantics, every rejection, a fuzz test, and real files."""

from __future__ import annotations

import csv
import io
import random
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from admbench.datasets.argoverse1.csv_reader import read_scenario, seq_id_from_name
from admbench.errors import AdmbenchError
from admbench.scene import OBJECT_TYPES
from admbench.scene.raw import AV_TRACK_ID, RawScene

HEADER = "TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME"
AV = AV_TRACK_ID
AGENT = "00000000-0000-0000-0000-000000008206"
OTHER = "00000000-0000-0000-0000-000000007735"
LATE = "00000000-0000-0000-0000-000000000777"  # seen only in the future
GAP = "00000000-0000-0000-0000-000000000555"  # appears at step 5, gone after step 9

Row = tuple[str, str, str, str, str, str]


def rows_0csv_like(steps: int = 50) -> list[Row]:
    """The official 0.csv's three tracks (AV, AGENT, OTHERS, all MIA), continued for ``steps`` steps.

    In 0.csv (timestamps 0 and 1): AV (5,10)->(10,10), AGENT (10,5)->(10,10), OTHERS (0,0)->(5,5).
    """
    rows: list[Row] = []
    for t in range(steps):
        rows.append((str(t), AV, "AV", str(5 + 5 * t), "10", "MIA"))
        rows.append((str(t), OTHER, "OTHERS", str(5 * t), str(5 * t), "MIA"))
        rows.append((str(t), AGENT, "AGENT", "10", str(5 + 5 * t), "MIA"))
    return rows


def rows_rich(steps: int = 50) -> list[Row]:
    """Realistic timestamps, a partial track, a future-only track, first appearance != id order."""
    rows: list[Row] = []
    for t in range(steps):
        ts = f"{315968203.70296454 + 0.1 * t!r}"
        if 5 <= t < 10:
            rows.append((ts, GAP, "OTHERS", f"{100.25 + t}", f"{-3.5 * t}", "PIT"))
        rows.append((ts, AGENT, "AGENT", f"{419.3545778179974 + t}", f"{1125.9280648873869 - t}", "PIT"))
        rows.append((ts, AV, "AV", f"{400.0 + 2 * t}", f"{1100.0 + t}", "PIT"))
        if t >= 25:
            rows.append((ts, LATE, "OTHERS", "1e2", "-0.5", "PIT"))
    return rows


def to_csv(rows: list[Row], header: str = HEADER, newline: str = "\n") -> bytes:
    return (header + newline + "".join(",".join(r) + newline for r in rows)).encode()


def read(data: bytes, split: str = "train", **kw) -> RawScene:
    return read_scenario(data, name="crafted/data/7.csv", split=split, **kw)


def rejects(data: bytes, match: str, split: str = "train") -> None:
    with pytest.raises(AdmbenchError, match=match) as info:
        read(data, split)
    assert str(info.value).startswith("crafted/data/7.csv: ")


# ----------------------------------------------------------------------------------- parsing


def test_official_0csv_is_rejected_for_too_few_timestamps() -> None:
    rejects(to_csv(rows_0csv_like(steps=2)), "2 unique timestamps, split train needs exactly 50")
    rejects(to_csv(rows_0csv_like(steps=2)), "2 unique timestamps, split test needs 20 to 50", "test")


def test_0csv_tracks_over_50_steps() -> None:
    scene = read(to_csv(rows_0csv_like()))
    assert scene.seq_id == 7 and scene.city == "MIA" and scene.source == "crafted/data/7.csv"
    assert scene.track_ids == [AV, OTHER, AGENT]  # file row order, not sorted ids
    assert [OBJECT_TYPES[i] for i in scene.object_types] == ["AV", "OTHERS", "AGENT"]
    assert scene.object_types.dtype == np.int8
    assert (scene.av_index, scene.agent_index, scene.num_observed) == (0, 2, 3)
    assert scene.timestamps.dtype == np.float64 and np.array_equal(scene.timestamps, np.arange(50.0))
    assert scene.positions.shape == (3, 50, 2) and scene.positions.dtype == np.float64
    assert scene.valid.all() and scene.valid.dtype == bool
    # the two timestamps of the official 0.csv
    assert scene.positions[0, :2].tolist() == [[5, 10], [10, 10]]
    assert scene.positions[2, :2].tolist() == [[10, 5], [10, 10]]
    assert scene.positions[1, :2].tolist() == [[0, 0], [5, 5]]
    assert scene.positions[2, 49].tolist() == [10, 250]


def test_order_partial_and_future_only_tracks() -> None:
    rows = rows_rich()
    scene = read(to_csv(rows))
    # first rows: AGENT then AV at t=0; GAP appears at t=5; LATE only from t=25 (future only)
    assert scene.track_ids == [AGENT, AV, GAP, LATE]
    assert scene.num_observed == 3 and scene.city == "PIT"
    assert (scene.agent_index, scene.av_index) == (0, 1)
    gap = scene.valid[2]
    assert gap[5:10].all() and gap.sum() == 5
    assert scene.positions[2, 4].tolist() == [0, 0] and scene.positions[2, 5].tolist() == [105.25, -17.5]
    assert scene.valid[3, 25:].all() and not scene.valid[3, :25].any()
    assert scene.positions[3, 30].tolist() == [100.0, -0.5]
    # bit-identical to Python's float for every value
    for ts, tid, _, x, y, _ in rows:
        i, t = scene.track_ids.index(tid), int(np.flatnonzero(scene.timestamps == float(ts))[0])
        assert scene.positions[i, t].tolist() == [float(x), float(y)]
    assert scene.valid.sum() == len(rows)


def test_column_order_crlf_trailing_lines_and_row_order() -> None:
    rows = rows_rich()
    base = read(to_csv(rows))
    perm = [5, 3, 0, 2, 4, 1]
    names = HEADER.split(",")
    shuffled = to_csv([tuple(r[i] for i in perm) for r in rows], header=",".join(names[i] for i in perm))
    for data in (shuffled, to_csv(rows, newline="\r\n"), to_csv(rows) + b"\n\n", to_csv(rows).rstrip(b"\n")):
        other = read(data)
        assert other.track_ids == base.track_ids
        assert np.array_equal(other.positions, base.positions) and np.array_equal(other.valid, base.valid)
    # rows out of time order: same tracks and values, order by first appearance in the file
    mixed = rows[:]
    random.Random(0).shuffle(mixed)
    other = read(to_csv(mixed))
    assert np.array_equal(other.timestamps, base.timestamps)
    for i, tid in enumerate(other.track_ids):
        j = base.track_ids.index(tid)
        assert np.array_equal(other.positions[i], base.positions[j]) and np.array_equal(other.valid[i], base.valid[j])


def test_test_split_accepts_20_to_50_timestamps() -> None:
    assert read(to_csv(rows_0csv_like(20)), "test").timestamps.size == 20
    assert read(to_csv(rows_0csv_like(50)), "test").timestamps.size == 50
    rejects(to_csv(rows_0csv_like(19)), "19 unique timestamps, split test needs 20 to 50", "test")
    rejects(to_csv(rows_0csv_like(51)), "51 unique timestamps, split test needs 20 to 50", "test")
    rejects(to_csv(rows_0csv_like(49)), "49 unique timestamps, split val needs exactly 50", "val")
    rejects(to_csv(rows_0csv_like(20)), "split sample needs exactly 50", "sample")
    with pytest.raises(AdmbenchError, match="unknown split 'test_obs'"):
        read(to_csv(rows_0csv_like(20)), "test_obs")


def test_paths_names_and_seq_ids(tmp_path: Path) -> None:
    path = tmp_path / "123.csv"
    path.write_bytes(to_csv(rows_0csv_like()))
    scene = read_scenario(path)
    assert scene.seq_id == 123 and scene.source == str(path)
    assert read_scenario(str(path), seq_id=9).seq_id == 9
    assert seq_id_from_name("a/forecasting_val_v1.1.tar.gz!val/data/42.csv") == 42
    with pytest.raises(AdmbenchError, match="stem 'abc' is not an integer"):
        read_scenario(to_csv(rows_0csv_like()), name="x/abc.csv")
    with pytest.raises(AdmbenchError, match="<bytes>: file name stem"):
        read_scenario(to_csv(rows_0csv_like()))
    assert read_scenario(to_csv(rows_0csv_like()), seq_id=5).source == "<bytes>"
    with pytest.raises(AdmbenchError, match=r"404\.csv: cannot read file: No such file"):
        read_scenario(tmp_path / "404.csv")


def test_plain_files_are_checked_before_they_are_read(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from admbench.datasets.argoverse1 import csv_reader

    reads: list[str] = []
    real_read = csv_reader.read_csv_file
    monkeypatch.setattr(csv_reader, "read_csv_file", lambda p, n=None: reads.append(str(p)) or real_read(p, n))
    named = tmp_path / "abc.csv"
    named.write_bytes(to_csv(rows_0csv_like()))
    with pytest.raises(AdmbenchError, match="stem 'abc' is not an integer"):
        read_scenario(named)
    assert reads == []  # refused on its name alone
    monkeypatch.setattr(csv_reader, "read_csv_file", real_read)
    huge = tmp_path / "77.csv"
    with open(huge, "wb") as fh:
        fh.truncate(csv_reader.MAX_CSV_BYTES + 1)  # sparse: nothing is written, nothing must be read
    with pytest.raises(AdmbenchError, match=r"77\.csv: file holds 67108865 bytes, more than a scenario CSV can"):
        read_scenario(huge)
    import os

    fifo = tmp_path / "78.csv"
    os.mkfifo(fifo)
    with pytest.raises(AdmbenchError, match=r"78\.csv: not a regular file"):
        read_scenario(fifo)


def test_a_file_outside_a_split_folder_is_not_called_split_test() -> None:
    with pytest.raises(AdmbenchError) as err:
        read(to_csv(rows_0csv_like(2)), None)
    assert "split" not in str(err.value).split(": ", 1)[1].split("(")[0]
    assert "2 unique timestamps, a scenario has 20 to 50 (the file is not in a split folder)" in str(err.value)
    assert read(to_csv(rows_0csv_like(20)), None).timestamps.size == 20


def test_a_wrong_file_header_is_not_echoed_whole() -> None:
    line = "root:x:0:0:root:/root:/bin/bash,daemon:x:1:1:daemon:/usr/sbin,bin:x:2:2:bin:/bin,sys:x:3:3,sync:x:4"
    with pytest.raises(AdmbenchError) as err:
        read((line + "\n1,2,3,4,5\n").encode())
    assert "/root:/bin/bash" not in str(err.value) and "sync" not in str(err.value)


# -------------------------------------------------------------------------------- rejections


def replace_field(rows: list[Row], index: int, column: int, value: str) -> list[Row]:
    out = list(rows)
    row = list(out[index])
    row[column] = value
    out[index] = tuple(row)  # type: ignore[assignment]
    return out


@pytest.mark.parametrize(
    ("header", "match"),
    [
        ("TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y", "missing column\\(s\\) CITY_NAME"),
        (HEADER + ",Z", "unexpected column\\(s\\) 'Z'"),
        ("TIMESTAMP,TRACK_ID,OBJECT_TYPE,x,Y,CITY_NAME", "missing column\\(s\\) X; unexpected column\\(s\\) 'x'"),
        ("TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,X,CITY_NAME", "header repeats column\\(s\\) 'X'"),
        ("\ufeff" + HEADER, "unexpected column\\(s\\) '\\\\ufeffTIMESTAMP'"),
    ],
)
def test_bad_headers(header: str, match: str) -> None:
    rows = rows_0csv_like()
    width = len(header.split(","))
    fitted = [tuple((list(r) + ["0"])[:width]) for r in rows]
    rejects(to_csv(fitted, header=header), match)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("row", "column", "value", "match"),
    [
        (4, 3, "abc", "line 6: X 'abc' is not a number"),
        (7, 4, "", "line 9: Y '' is not a number"),
        (0, 0, "1_0", "line 2: TIMESTAMP '1_0' is not a number"),
        (9, 3, " 1.5", "line 11: X ' 1.5' is not a number"),
        (3, 4, "nan", "line 5: Y 'nan' is not finite"),
        (5, 0, "inf", "line 7: TIMESTAMP 'inf' is not finite"),
        (8, 3, "1e999", "line 10: X '1e999' is not finite"),
        (1, 2, "CAR", "line 3: unknown OBJECT_TYPE 'CAR' \\(expected one of AV, AGENT, OTHERS\\)"),
        (1, 2, "OTHERSXXX", "line 3: unknown OBJECT_TYPE 'OTHERSXXX'"),
        (1, 2, "av", "line 3: unknown OBJECT_TYPE 'av'"),
        (6, 5, "NYC", "line 8: unknown CITY_NAME 'NYC' \\(expected one of MIA, PIT\\)"),
        (6, 5, "PIT", "mixed CITY_NAME: line 2 says 'MIA', line 8 says 'PIT'"),
        (2, 1, "", "line 4: empty TRACK_ID"),
        (2, 2, "OTHERS", "line 4: track 00000000-0000-0000-0000-000000008206 changes OBJECT_TYPE"),
    ],
)
def test_bad_fields(row: int, column: int, value: str, match: str) -> None:
    rejects(to_csv(replace_field(rows_0csv_like(), row, column, value)), match)


def test_structure_errors() -> None:
    good = to_csv(rows_0csv_like())
    rejects(b"", "empty file")
    rejects(b" \n\n", "empty file")
    rejects(HEADER.encode() + b"\n", "no data rows after the header")
    rejects(HEADER.encode(), "no data rows after the header")
    rejects(good.replace(b"\n5,", b"\n5,extra,", 1), "line 17 has 7 fields, expected 6")
    rejects(good.replace(b"\n5,", b"\n\n5,", 1), "line 17 has 1 fields, expected 6")
    rejects(good.replace(b",MIA\n", b"\n", 1), "line 2 has 5 fields, expected 6")
    rejects(good.replace(b"AGENT", b'"AGENT"', 1), "quoted fields")
    rejects(good.replace(b"OTHERS", b"OTH\0RS", 1), r"not a text CSV \(binary byte 0x00 at offset \d+\)")
    garbage = random.Random(5).randbytes(3000)
    assert b'"' in garbage and garbage.count(b"\n") > 2  # what made it "quoted fields" before
    rejects(garbage, r"not a text CSV \(binary byte 0x")
    rejects(good.replace(b"OTHERS", b"OTH\x1bRS", 1), "binary byte 0x1b")
    rejects(good.replace(b"8206", b"82\xff\xfe", 1), "TRACK_ID is not valid UTF-8")
    rejects(b"TIME\xffSTAMP" + good[9:], "header is not UTF-8")
    rejects(good.replace(b"8206", b"8" * 300, 1), "line 4: TRACK_ID of 332 bytes \\(at most 256 supported\\)")


def test_agent_rules() -> None:
    rows = rows_0csv_like()
    no_agent_at_3 = [r for r in rows if not (r[1] == AGENT and r[0] == "3")]
    rejects(to_csv(no_agent_at_3), "0 AGENT rows at step 3 \\(the AGENT must be one track present at every timestamp\\)")
    second = rows + [("4", "00000000-0000-0000-0000-000000000999", "AGENT", "1", "1", "MIA")]
    rejects(to_csv(second), "2 AGENT rows at step 4")
    split = [(t, "00000000-0000-0000-0000-000000000999" if tid == AGENT and int(t) >= 25 else tid, k, x, y, c)
             for t, tid, k, x, y, c in rows]
    rejects(to_csv(split), "2 tracks have OBJECT_TYPE AGENT, expected one")
    none = [r if r[1] != AGENT else (r[0], r[1], "OTHERS", *r[3:]) for r in rows]
    rejects(to_csv(none), "no AGENT rows")


def test_av_rules() -> None:
    rows = rows_0csv_like()
    none = [r if r[1] != AV else (r[0], r[1], "OTHERS", *r[3:]) for r in rows]
    rejects(to_csv(none), "no AV rows")
    for step, match in ((18, "step\\(s\\) 18,"), (19, "step\\(s\\) 19,")):
        holed = [r for r in rows if not (r[1] == AV and r[0] == str(step))]
        rejects(to_csv(holed), f"the AV has no row at {match} needed for the scene frame")
    late = [r for r in rows if not (r[1] == AV and int(r[0]) < 20)]
    rejects(to_csv(late), "the AV has no row at step\\(s\\) 18, 19")
    two = rows + [("3", "00000000-0000-0000-0000-000000000998", "AV", "1", "1", "MIA")]
    rejects(to_csv(two), "2 tracks have OBJECT_TYPE AV, expected one")
    # an AV missing elsewhere is fine
    assert read(to_csv([r for r in rows if not (r[1] == AV and r[0] == "30")])).valid[0].sum() == 49


def test_duplicate_rows() -> None:
    rows = rows_0csv_like()
    rejects(to_csv(rows + [rows[4]]), f"lines 6 and 152: track {OTHER} has two rows at TIMESTAMP '1'")
    # the same timestamp written differently is the same timestamp
    rejects(to_csv(rows + [("1.0",) + rows[4][1:]]), "lines 6 and 152: track .* two rows at TIMESTAMP '1'")


# ------------------------------------------------------------------------------------ fuzzing

SMALL = to_csv(rows_0csv_like(20))
ALPHABET = b"0123456789.,-+e\n\rAGENTOVSMIPT \"x\xff\0"


@st.composite
def mutations(draw: st.DrawFn) -> bytes:
    data = bytearray(SMALL)
    for _ in range(draw(st.integers(1, 4))):
        pos = draw(st.integers(0, len(data)))
        kind = draw(st.sampled_from(["replace", "insert", "delete", "cut", "field"]))
        byte = draw(st.sampled_from(list(ALPHABET)))
        if kind == "replace" and pos < len(data):
            data[pos] = byte
        elif kind == "insert":
            data[pos:pos] = bytes([byte])
        elif kind == "delete":
            del data[pos : pos + draw(st.integers(1, 40))]
        elif kind == "cut":
            del data[pos:]
        elif kind == "field":
            fields = bytes(data).split(b",")
            if fields:
                i = draw(st.integers(0, len(fields) - 1))
                fields[i] = draw(st.binary(max_size=12))
                data = bytearray(b",".join(fields))
    return bytes(data)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=mutations(), split=st.sampled_from(["test", "train"]))
def test_fuzz_only_admbench_errors(data: bytes, split: str) -> None:
    try:
        scene = read_scenario(data, name="fuzz/1.csv", split=split)
    except AdmbenchError as exc:
        assert str(exc).startswith("fuzz/1.csv: ")
        return
    n, t = len(scene.track_ids), scene.timestamps.size
    assert scene.positions.shape == (n, t, 2) and scene.valid.shape == (n, t)
    assert 20 <= t <= 50 and np.all(np.diff(scene.timestamps) > 0)
    assert OBJECT_TYPES[scene.object_types[scene.agent_index]] == "AGENT" and scene.valid[scene.agent_index].all()
    assert OBJECT_TYPES[scene.object_types[scene.av_index]] == "AV"


# ---------------------------------------------------------------------------------- real data


def reference(data: bytes) -> tuple[list[str], int, dict[tuple[str, float], tuple[float, float]]]:
    """HiVT's reading in plain Python: actor order, observed count, every (track, time) -> x, y."""
    rows = list(csv.reader(io.StringIO(data.decode())))[1:]
    stamps = sorted({float(r[0]) for r in rows})
    observed = set(stamps[:20])
    order = list(dict.fromkeys(r[1] for r in rows if float(r[0]) in observed))
    num_observed = len(order)
    order += [t for t in dict.fromkeys(r[1] for r in rows) if t not in order]
    return order, num_observed, {(r[1], float(r[0])): (float(r[3]), float(r[4])) for r in rows}


@pytest.mark.realdata
def test_real_sample_scenes_match_plain_python(real_root: Path) -> None:
    for path in sorted((real_root / "forecasting_sample" / "data").glob("*.csv")):
        scene = read_scenario(path, split="sample")
        order, num_observed, cells = reference(path.read_bytes())
        assert scene.track_ids == order and scene.num_observed == num_observed
        assert scene.track_ids[scene.av_index] == AV and scene.valid.sum() == len(cells)
        for (tid, ts), xy in cells.items():
            i, t = order.index(tid), int(np.searchsorted(scene.timestamps, ts))
            assert scene.valid[i, t] and tuple(scene.positions[i, t]) == xy  # bit-identical


@pytest.mark.realdata
def test_real_archive_scenes_match_plain_python(real_root: Path) -> None:
    from admbench.datasets.argoverse1.sources import ArchiveSource

    source = ArchiveSource(real_root / "forecasting_val_mini.tar.gz")
    wanted = set(source_ids := [9, 21, 47, 50, 56, 101, 1011, 1019, 3997])
    seen = []
    for f in source.iter_files(wanted):
        scene = read_scenario(f.data, name=f.name, split="val", seq_id=f.seq_id)
        order, num_observed, cells = reference(f.data)
        assert scene.track_ids == order and scene.num_observed == num_observed
        tracks = np.array([order.index(tid) for tid, _ in cells])
        steps = np.searchsorted(scene.timestamps, [ts for _, ts in cells])
        assert np.array_equal(scene.positions[tracks, steps], np.array(list(cells.values())))
        assert scene.valid.sum() == len(cells) and not scene.positions[~scene.valid].any()
        seen.append(f.seq_id)
    assert sorted(seen) == source_ids


def test_track_hash_collisions_fall_back_to_exact_grouping(monkeypatch: pytest.MonkeyPatch) -> None:
    import admbench.datasets.argoverse1.csv_reader as reader

    rows = rows_rich()
    expected = read(to_csv(rows))
    monkeypatch.setattr(reader, "MIX", np.zeros_like(reader.MIX))  # every id of a length collides
    got = read(to_csv(rows))
    assert got.track_ids == expected.track_ids and np.array_equal(got.positions, expected.positions)


def test_non_ascii_and_unequal_length_track_ids() -> None:
    rows = [(t, {AGENT: "agent-é", OTHER: "o"}.get(tid, tid), *rest) for t, tid, *rest in rows_0csv_like()]
    scene = read(to_csv(rows))
    assert scene.track_ids == [AV, "o", "agent-é"] and scene.agent_index == 2


def test_rows_at_now_follow_file_row_order() -> None:
    """HiVT queries lanes per row of ``df[TIMESTAMP == timestamps[19]]`` in file order; the reader
    records that order, which differs from the actor order when rows of step 19 are shuffled."""
    rows = rows_0csv_like()
    at19 = [i for i, r in enumerate(rows) if r[0] == "19"]
    rows[at19[0]], rows[at19[2]] = rows[at19[2]], rows[at19[0]]  # AGENT row first, AV row last
    raw = read(to_csv(rows))
    assert raw.track_ids == [AV, OTHER, AGENT]  # actor order: first appearance (step 0)
    assert raw.rows_at_now.tolist() == [2, 1, 0]  # AGENT, OTHERS, AV as the file lists step 19
