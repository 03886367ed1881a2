"""The leaderboard h5: layout field by field against an official-style writer, validation of broken
files, and local scoring."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from admbench.errors import AdmbenchError
from admbench.metrics.argoverse1 import leaderboard_metrics
from admbench.submission import argoverse1_h5 as submission
from admbench.submission.argoverse1_h5 import (
    read_submission,
    score_submission,
    validate_submission,
    write_submission_h5,
)


def official_style_rows(data, probabilities):
    """Row by row as the official generate_forecasting_h5 builds them (independent of admbench)."""
    out = []
    for key, value in data.items():
        flat = value.reshape(-1, 2)
        for i, (x, y) in enumerate(flat):
            row = [key, np.float32(x), np.float32(y)]
            if probabilities is not None:
                row.append(probabilities[key][i // 30])
            out.append(row)
    return np.array(out)


def _data(n_seq=4, n=6, seed=0):
    rng = np.random.default_rng(seed)
    ids = [int(i) for i in rng.choice(100000, size=n_seq, replace=False)]
    traj = {i: rng.normal(scale=1000.0, size=(n, 30, 2)) for i in ids}  # float64 with float32-lossy digits
    probs = {i: rng.dirichlet(np.ones(n)) for i in ids}
    return traj, probs


@pytest.mark.parametrize("with_probs", [True, False])
def test_layout_matches_official(tmp_path: Path, with_probs: bool) -> None:
    traj, probs = _data()
    p = probs if with_probs else None
    path = write_submission_h5(traj, p, tmp_path / "sub.h5")
    ref_path = tmp_path / "ref.h5"
    with h5py.File(ref_path, "w") as hf:
        hf.create_dataset("argoverse_forecasting", data=official_style_rows(traj, p), compression="gzip",
                          compression_opts=9)
    with h5py.File(path, "r") as a, h5py.File(ref_path, "r") as b:
        assert list(a.keys()) == ["argoverse_forecasting"]
        da, db = a["argoverse_forecasting"], b["argoverse_forecasting"]
        assert da.dtype == np.float64 == db.dtype
        assert da.shape == db.shape == (4 * 6 * 30, 4 if with_probs else 3)
        assert da.compression == "gzip" and da.compression_opts == 9
        assert da.chunks is not None and da.chunks == db.chunks  # h5py's automatic chunking
        assert (da.shuffle, da.fletcher32, da.maxshape, da.scaleoffset) == (db.shuffle, db.fletcher32, db.maxshape,
                                                                              db.scaleoffset)
        assert dict(da.attrs) == dict(db.attrs) == {}
        rows, ref = da[()], db[()]
    np.testing.assert_array_equal(rows, ref)  # bit-identical, float32 rounding of x/y included
    first = next(iter(traj))
    assert np.all(rows[:180, 0] == first)  # ordered by sequence, then trajectory, then step
    np.testing.assert_array_equal(rows[30:60, 1:3], traj[first][1].astype(np.float32))
    assert not np.array_equal(rows[:, 1:3], np.concatenate(list(traj.values())).reshape(-1, 2))  # really rounded
    if with_probs:
        assert np.all(rows[30:60, 3] == probs[first][1])
    assert validate_submission(path, traj.keys(), require_probabilities=with_probs) == []
    back, back_p = read_submission(path)
    assert list(back) == list(traj)
    np.testing.assert_array_equal(back[first], traj[first].astype(np.float32))
    if with_probs:
        np.testing.assert_array_equal(back_p[first], probs[first])
    else:
        assert back_p is None
    assert not list(tmp_path.glob(".*tmp*"))  # nothing half-written left behind


def test_writer_rejects_bad_input(tmp_path: Path) -> None:
    traj, probs = _data(n_seq=2)
    k = next(iter(traj))
    with pytest.raises(AdmbenchError, match="30, 2"):
        write_submission_h5({k: np.zeros((6, 29, 2))}, None, tmp_path / "a.h5")
    with pytest.raises(AdmbenchError, match="probabilities"):
        write_submission_h5(traj, {k: probs[k][:5]}, tmp_path / "a.h5")
    with pytest.raises(AdmbenchError, match="not an int"):
        write_submission_h5({"12": np.zeros((6, 30, 2))}, None, tmp_path / "a.h5")
    assert not (tmp_path / "a.h5").exists()


def _write_raw(path: Path, rows, name="argoverse_forecasting", extra=False) -> Path:
    with h5py.File(path, "w") as hf:
        hf.create_dataset(name, data=rows, compression="gzip", compression_opts=9)
        if extra:
            hf.create_dataset("other", data=np.zeros(3))
    return path


BROKEN = {
    "missing": ("expected sequence ids missing", lambda r, ids: r[r[:, 0] != ids[0]]),
    "unexpected": ("unexpected sequence ids", lambda r, ids: np.concatenate([r, _with_id(r[:180], 7)])),
    "duplicate": ("more than one run", lambda r, ids: np.concatenate([r, r[:180]])),
    "five_modes": ("without exactly 6x30", lambda r, ids: np.delete(r, np.s_[0:30], axis=0)),
    "nan": ("non-finite", lambda r, ids: _set(r, (5, 1), np.nan)),
    "inf": ("non-finite", lambda r, ids: _set(r, (5, 2), np.inf)),
    "prob_above_one": ("outside [0, 1]", lambda r, ids: _set(r, (slice(0, 30), 3), 1.5)),
    "prob_negative": ("outside [0, 1]", lambda r, ids: _set(r, (slice(0, 30), 3), -0.1)),
    "prob_sum": ("not summing to 1", lambda r, ids: _set(r, (slice(0, 30), 3), r[0, 3] + 0.01)),
    "prob_varies": ("not constant", lambda r, ids: _set(r, (3, 3), r[3, 3] + 1e-4)),
    "no_probs": ("no probability column", lambda r, ids: r[:, :3]),
    "five_columns": ("5 columns", lambda r, ids: np.concatenate([r, r[:, :1]], axis=1)),
    "float32": ("dtype is float32", lambda r, ids: r.astype(np.float32)),
    "fractional_id": ("not integers", lambda r, ids: _set(r, (0, 0), r[0, 0] + 0.5)),
}


def _with_id(rows, seq_id):
    rows = rows.copy()
    rows[:, 0] = seq_id
    return rows


def _set(rows, where, value):
    rows = rows.copy()
    rows[where] = value
    return rows


@pytest.mark.parametrize("defect", sorted(BROKEN))
def test_validate_catches_each_defect(tmp_path: Path, defect: str) -> None:
    traj, probs = _data(n_seq=3, seed=1)
    good = write_submission_h5(traj, probs, tmp_path / "good.h5")
    ids = list(traj)
    assert validate_submission(good, ids) == []
    rows, _ = h5py.File(good, "r")["argoverse_forecasting"][()], None
    expected, make = BROKEN[defect]
    bad = _write_raw(tmp_path / f"{defect}.h5", make(rows, ids))
    problems = validate_submission(bad, ids)
    assert any(expected in p for p in problems), problems


def test_validate_structural_defects(tmp_path: Path) -> None:
    traj, probs = _data(n_seq=2)
    rows = submission._rows(traj, probs)
    assert "no dataset" in validate_submission(_write_raw(tmp_path / "a.h5", rows, name="forecasts"), traj)[0]
    assert "unexpected objects" in validate_submission(_write_raw(tmp_path / "b.h5", rows, extra=True), traj)[0]
    assert "dimensions" in validate_submission(_write_raw(tmp_path / "c.h5", rows.reshape(-1)), traj)[-1]
    (tmp_path / "d.h5").write_bytes(b"not hdf5 at all")
    assert "not a readable HDF5" in validate_submission(tmp_path / "d.h5", traj)[0]
    assert validate_submission(tmp_path / "e.h5", traj) == ["no such file"]  # the caller names the file, once
    assert validate_submission(_write_raw(tmp_path / "f.h5", rows[:, :3]), traj, require_probabilities=False) == []
    assert validate_submission(write_submission_h5(traj, probs, tmp_path / "g.h5"), None) == []


def test_score_submission(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    ids = np.array([11, 5, 42])
    gt = rng.normal(size=(3, 30, 2)).cumsum(1) + 1000.0
    traj = {int(i): gt[j] + rng.normal(scale=1.5, size=(6, 30, 2)) for j, i in enumerate(ids)}
    probs = {int(i): rng.dirichlet(np.ones(6)) for i in ids}
    path = write_submission_h5(traj, probs, tmp_path / "s.h5")
    monkeypatch.setattr(submission, "ground_truth_from_shards", lambda shards, split: (ids, gt, ["MIA"] * 3))
    got = score_submission(path, tmp_path)
    f = np.stack([traj[int(i)] for i in ids]).astype(np.float32)
    p = np.stack([probs[int(i)] for i in ids])
    want = leaderboard_metrics(f, gt, p)
    for k in (1, 3, 6):
        assert got[k] == pytest.approx(want[k], abs=1e-12)
    monkeypatch.setattr(submission, "ground_truth_from_shards", lambda shards, split: (np.array([1, 2]), gt[:2], []))
    with pytest.raises(AdmbenchError, match="invalid submission"):
        score_submission(path, tmp_path)
