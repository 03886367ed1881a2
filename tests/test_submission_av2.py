"""The Argoverse 2 challenge Parquet: written by admbench and read by av2's ``ChallengeSubmission``,
every defect kind validate reports, scoring against the annotation format as the challenge script
does, the CLI's format dispatch, and a round trip on the real scenarios' focal tracks."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from admbench.cli import cli
from admbench.errors import AdmbenchError
from admbench.metrics.argoverse2 import LEADERBOARD_COLUMNS
from admbench.submission.argoverse2_parquet import (
    read_annotations,
    score_submission_parquet,
    submission_table,
    validate_submission_parquet,
    write_submission_parquet,
)

REPO = Path(__file__).resolve().parent.parent
AV2_ROOT = Path(os.environ.get("ADMBENCH_AV2_DATA", REPO.parent / "shared" / "data" / "argoverse2"))


def _predictions(n: int = 4, tracks: tuple[str, ...] = ("F", "7"), seed: int = 0):
    """Predictions plus the matching annotations table (focal track "F" in every scenario)."""
    rng = np.random.default_rng(seed)
    preds, ann = {}, []
    for i in range(n):
        sid = f"scen-{i:03d}"
        p = rng.dirichlet(np.ones(6))
        gt = np.cumsum(rng.normal(size=(len(tracks), 60, 2)), axis=1) + rng.normal(scale=500, size=(1, 1, 2))
        preds[sid] = {t: (gt[j][None] + rng.normal(scale=2.0, size=(6, 60, 2)), p) for j, t in enumerate(tracks)}
        ann += [(sid, t, t == "F", gt[j, :, 0].tolist(), gt[j, :, 1].tolist()) for j, t in enumerate(tracks)]
    cols = ("scenario_id", "track_id", "is_focal_track", "gt_trajectory_x", "gt_trajectory_y")
    return preds, pa.table({c: [row[i] for row in ann] for i, c in enumerate(cols)})


@pytest.fixture()
def files(tmp_path: Path):
    preds, ann = _predictions()
    sub = write_submission_parquet(preds, tmp_path / "sub.parquet")
    pq.write_table(ann, tmp_path / "ann.parquet")
    return preds, sub, tmp_path / "ann.parquet"


def test_written_file_has_the_official_schema_and_av2_reads_it(files) -> None:
    preds, sub, _ = files
    table = pq.read_table(sub)
    assert table.schema.names == ["scenario_id", "track_id", "probability", "predicted_trajectory_x",
                                  "predicted_trajectory_y"]
    assert table.num_rows == 4 * 2 * 6
    assert [str(t) for t in table.schema.types] == ["string", "string", "double", "list<element: double>",
                                                    "list<element: double>"]
    assert not list(sub.parent.glob(".sub.parquet.tmp-*"))
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission")
    read = submission.ChallengeSubmission.from_parquet(sub)
    assert set(read.predictions) == set(preds)
    for sid, tracks in preds.items():
        probs, trajs = read.predictions[sid]
        order = np.argsort(-tracks["F"][1], kind="stable")  # av2 sorts by descending probability
        np.testing.assert_array_equal(probs, tracks["F"][1][order] / tracks["F"][1].sum())
        for tid, (traj, _) in tracks.items():
            np.testing.assert_array_equal(trajs[tid], traj[order])


def test_av2_written_file_validates_and_scores_like_ours(files, tmp_path: Path) -> None:
    preds, sub, ann = files
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission")
    theirs = tmp_path / "av2.parquet"
    submission.ChallengeSubmission({s: (t["F"][1], {k: v[0] for k, v in t.items()}) for s, t in preds.items()}
                                   ).to_parquet(theirs)
    expected = read_annotations(ann).focal()
    assert validate_submission_parquet(theirs, expected) == []  # large_string ids and pandas metadata accepted
    assert score_submission_parquet(theirs, ann)[0] == pytest.approx(score_submission_parquet(sub, ann)[0],
                                                                     abs=1e-12)


def _challenge_reference(sub: Path, ann: Path) -> dict[str, float]:
    """The challenge script's compute_track_results and summary, with av2's reader and metrics (its
    per-track lookup adapted to av2 0.3's per-scenario probabilities)."""
    metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission")
    read = submission.ChallengeSubmission.from_parquet(sub)
    rows = {c: [] for c, _, _ in LEADERBOARD_COLUMNS}
    for r in pq.read_table(ann).to_pylist():
        if not r["is_focal_track"]:
            continue
        probs, trajs = read.predictions[r["scenario_id"]]
        traj, gt = trajs[r["track_id"]], np.stack([r["gt_trajectory_x"], r["gt_trajectory_y"]], axis=-1)
        fde, ade = metrics.compute_fde(traj, gt), metrics.compute_ade(traj, gt)
        missed = metrics.compute_is_missed_prediction(traj, gt)
        i_fde, i_ade = np.argmin(fde[:6]), np.argmin(ade[:6])
        values = (fde[i_fde], fde[0], ade[i_ade], ade[0], missed[i_fde], missed[0],
                  metrics.compute_brier_fde(traj, gt, probs, normalize=True)[i_fde],
                  metrics.compute_brier_ade(traj, gt, probs, normalize=True)[i_ade])
        for (c, _, _), v in zip(LEADERBOARD_COLUMNS, values):
            rows[c].append(float(v))
    return {c: float(np.mean(v)) for c, v in rows.items()}


def test_score_equals_the_challenge_script(files) -> None:
    _, sub, ann = files
    ours, notes = score_submission_parquet(sub, ann)
    ref = _challenge_reference(sub, ann)
    assert notes == []
    for column, value in ref.items():
        assert ours[column] == pytest.approx(value, abs=1e-9), column
    assert ours["minADE@FDE (K=6)"] >= ours["minADE (K=6)"]


# ---- every defect kind -------------------------------------------------------------------------

def _replace(table: pa.Table, name: str, array) -> pa.Table:
    return table.set_column(table.schema.get_field_index(name), name, array)


def _lists(table: pa.Table, name: str, fn, value_type=pa.float64()) -> pa.Array:
    rows = table.column(name).to_pylist()
    return pa.array([fn(i, r) for i, r in enumerate(rows)], type=pa.list_(value_type))


def _defects():
    """(name, table -> broken table, expected message fragment)."""
    def nth_prob(i, v):
        return lambda t: _replace(t, "probability", pa.array(
            [v if j == i else p for j, p in enumerate(t.column("probability").to_pylist())], type=pa.float64()))

    return [
        ("missing column", lambda t: t.drop_columns(["probability"]), "missing columns ['probability']"),
        ("extra column", lambda t: t.append_column("map_id", pa.array(range(t.num_rows))), "extra columns ['map_id']"),
        ("int scenario ids", lambda t: _replace(t, "scenario_id", pa.array(range(t.num_rows))),
         "column scenario_id is int64, expected string"),
        ("string probabilities", lambda t: _replace(t, "probability", pc.cast(t.column("probability"), pa.string())),
         "column probability is string, expected double"),
        ("int trajectories", lambda t: _replace(t, "predicted_trajectory_x", _lists(
            t, "predicted_trajectory_x", lambda i, r: [int(v) for v in r], pa.int64())),
         "predicted_trajectory_x is list<element: int64>, expected list<double>"),
        ("no rows", lambda t: t.slice(0, 0), "no rows"),
        ("null probability", lambda t: _replace(t, "probability", pa.array(
            [None] + t.column("probability").to_pylist()[1:], type=pa.float64())), "null values"),
        ("59 steps", lambda t: _replace(t, "predicted_trajectory_y", _lists(
            t, "predicted_trajectory_y", lambda i, r: r[:59] if i == 3 else r)), "not 60 steps (lengths [59]"),
        ("NaN position", lambda t: _replace(t, "predicted_trajectory_x", _lists(
            t, "predicted_trajectory_x", lambda i, r: [np.nan] + r[1:] if i == 5 else r)), "NaN or infinite"),
        ("probability > 1", nth_prob(0, 1.5), "outside [0, 1]"),
        ("duplicate row", lambda t: pa.concat_tables([t, t.slice(2, 1)]), "2 duplicate rows"),
        ("5 modes", lambda t: t.slice(1), "without exactly 6 rows (found [5])"),
        ("sum 0.9", lambda t: _replace(t, "probability", pc.multiply(t.column("probability"), 0.9)),
         "do not sum to 1"),
        ("tracks differ", lambda t: _replace(t, "probability", pa.array(
            [p if j < 6 or j >= 12 else 1 / 6 for j, p in enumerate(t.column("probability").to_pylist())],
            type=pa.float64())), "carry different probabilities"),
        ("missing scenario", lambda t: t.filter(pc.not_equal(t.column("scenario_id"), "scen-002")),
         "1 expected scenarios missing: scen-002"),
        ("missing focal track", lambda t: t.filter(pc.invert(pc.and_(pc.equal(t.column("scenario_id"), "scen-001"),
                                                                   pc.equal(t.column("track_id"), "F")))),
         "scored tracks missing (scenario/track): scen-001/F"),
        ("unexpected scenario", lambda t: pa.concat_tables([t, _replace(t.slice(0, 12), "scenario_id",
                                                                       pa.array(["other"] * 12))]),
         "unexpected scenarios (not among those expected): other"),
    ]


@pytest.mark.parametrize("name,breaks,message", _defects(), ids=[d[0] for d in _defects()])
def test_each_defect_is_reported(files, tmp_path: Path, name: str, breaks, message: str) -> None:
    _, sub, ann = files
    bad = tmp_path / "bad.parquet"
    pq.write_table(breaks(pq.read_table(sub)), bad)
    problems = validate_submission_parquet(bad, read_annotations(ann).focal())
    assert len(problems) >= 1 and any(message in p for p in problems), problems
    if name not in ("extra column", "unexpected scenario"):  # the two av2's scorer ignores
        with pytest.raises(AdmbenchError, match="invalid submission"):
            score_submission_parquet(bad, ann)


def test_sum_and_k_defects_are_what_av2_refuses(files, tmp_path: Path) -> None:
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission")
    _, sub, _ = files
    table = pq.read_table(sub)
    for broken in (_replace(table, "probability", pc.multiply(table.column("probability"), 0.9)), table.slice(1)):
        pq.write_table(broken, tmp_path / "x.parquet")
        with pytest.raises(ValueError):
            submission.ChallengeSubmission.from_parquet(tmp_path / "x.parquet")


def test_top_probability_tie_makes_k1_undefined(tmp_path: Path) -> None:
    preds, ann = _predictions(n=2, tracks=("F",))
    for tracks in preds.values():
        tracks["F"] = (tracks["F"][0], np.array([0.3, 0.3, 0.1, 0.1, 0.1, 0.1]))
    sub = write_submission_parquet(preds, tmp_path / "tie.parquet")
    pq.write_table(ann, tmp_path / "ann.parquet")
    problems = validate_submission_parquet(sub)
    assert len(problems) == 1 and "K=1 undefined for 2 tracks" in problems[0]
    results, notes = score_submission_parquet(sub, tmp_path / "ann.parquet")  # scored, with a note
    assert len(notes) == 1 and "file order" in notes[0]
    identical = {s: {"F": (np.repeat(t["F"][0][:1], 6, axis=0), np.full(6, 1 / 6))} for s, t in preds.items()}
    assert validate_submission_parquet(write_submission_parquet(identical, tmp_path / "same.parquet")) == []


def test_unreadable_and_missing_files(tmp_path: Path) -> None:
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"PAR1 not really")
    assert "not a readable Parquet file" in validate_submission_parquet(junk)[0]
    assert validate_submission_parquet(tmp_path / "none.parquet") == ["no such file"]


def test_writer_rejects_bad_predictions(tmp_path: Path) -> None:
    preds, _ = _predictions(n=1)
    (sid, tracks), = preds.items()
    good = tracks["F"]
    cases = [
        ({sid: {"F": (good[0][:, :59], good[1])}}, "must be \\(K>=1, 60, 2\\)"),
        ({sid: {"F": (good[0], good[1][:5])}}, "5 probabilities for 6"),
        ({sid: {"F": (good[0], -good[1])}}, ">= 0 with a positive sum"),
        ({sid: {"F": (good[0] * np.nan, good[1])}}, "non-finite"),
        ({sid: {"F": good, "7": (good[0], np.full(6, 1 / 6))}}, "differ from the scenario's other tracks"),
        ({1: {"F": good}}, "not a non-empty string"),
        ({}, "no scenarios"),
    ]
    for bad, message in cases:
        with pytest.raises(AdmbenchError, match=message):
            write_submission_parquet(bad, tmp_path / "w.parquet")
        assert not (tmp_path / "w.parquet").exists()
    scaled = submission_table({sid: {"F": (good[0], good[1] * 3)}})  # normalised on writing
    assert pc.sum(scaled.column("probability")).as_py() == pytest.approx(1.0, abs=1e-15)


def test_bad_annotations_are_one_line_errors(files, tmp_path: Path) -> None:
    _, sub, ann = files
    table = pq.read_table(ann)
    cases = [
        (table.drop_columns(["is_focal_track"]), "missing columns"),
        (_replace(table, "is_focal_track", pa.array([False] * table.num_rows)), "exactly one focal track"),
        (_replace(table, "gt_trajectory_x", _lists(table, "gt_trajectory_x", lambda i, r: r[:50])), "not 60 finite"),
        (pa.concat_tables([table, table.slice(0, 1)]), "annotated more than once"),
    ]
    for broken, message in cases:
        pq.write_table(broken, tmp_path / "bad-ann.parquet")
        with pytest.raises(AdmbenchError, match=message):
            score_submission_parquet(sub, tmp_path / "bad-ann.parquet")


# ---- the command line ---------------------------------------------------------------------------

def test_cli_validate_and_score(files, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _, sub, ann = files
    runner = CliRunner()
    ok = runner.invoke(cli, ["submit", "validate", str(sub), "--annotations", str(ann)])
    assert ok.exit_code == 0 and "valid Argoverse 2 submission" in ok.output and "all 4 scenarios" in ok.output
    bad = tmp_path / "bad.parquet"
    pq.write_table(pq.read_table(sub).slice(1), bad)
    res = runner.invoke(cli, ["submit", "validate", str(bad)])
    assert res.exit_code == 1 and "without exactly 6 rows" in res.output
    scored = runner.invoke(cli, ["submit", "score", str(sub), "--annotations", str(ann)])
    assert scored.exit_code == 0, scored.output
    header, _, values = scored.output.splitlines()[:3]
    assert header == "| " + " | ".join(c for c, _, _ in LEADERBOARD_COLUMNS) + " |"
    ours = score_submission_parquet(sub, ann)[0]
    assert values == "| " + " | ".join(f"{np.around(ours[c], 4):.4f}" for c, _, _ in LEADERBOARD_COLUMNS) + " |"
    assert "minADE@FDE (K=6)" in scored.output

    def fails(*args: object) -> str:
        from admbench.cli import main

        with pytest.raises(SystemExit) as exc:
            main([str(a) for a in args])
        err = capsys.readouterr().err
        assert exc.value.code == 2 and err.startswith("admbench: error:") and err.count("\n") == 1, err
        return err

    assert "needs --annotations" in fails("submit", "score", sub)
    assert "--shards do(es) not apply to an Argoverse 2" in fails("submit", "score", sub, "--annotations", ann,
                                                                  "--shards", tmp_path)
    assert "invalid submission" in fails("submit", "score", bad, "--annotations", ann)
    assert "no such file" in fails("submit", "validate", tmp_path / "none.parquet")
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    assert "neither an HDF5 file" in fails("submit", "validate", text)
    h5 = tmp_path / "av1.h5"
    from admbench.submission.argoverse1_h5 import write_submission_h5

    rng = np.random.default_rng(0)
    write_submission_h5({1: rng.normal(size=(6, 30, 2))}, {1: np.full(6, 1 / 6)}, h5)
    assert "--annotations do(es) not apply to an Argoverse 1" in fails("submit", "validate", h5, "--annotations", ann)
    av1 = runner.invoke(cli, ["submit", "validate", str(h5)])
    assert av1.exit_code == 0 and "valid (sequence ids not checked)" in av1.output  # the AV1 path, unchanged
    assert "needs --shards" in fails("submit", "score", h5)


# ---- the real scenarios ---------------------------------------------------------------------------

def _real_scenarios():
    if not AV2_ROOT.is_dir():
        pytest.skip(f"real Argoverse 2 scenarios not found at {AV2_ROOT} (set ADMBENCH_AV2_DATA)")
    return sorted(AV2_ROOT.glob("*/*/scenario_*.parquet"))


@pytest.mark.realdata
def test_real_focal_tracks_round_trip(tmp_path: Path) -> None:
    """The real scenarios' focal futures (and scored tracks) as annotations; predictions are the focal
    future itself, shifted copies and a constant-velocity guess, written by admbench, read by av2."""
    preds, ann, observed_only = {}, [], []
    for path in _real_scenarios():
        t = pq.read_table(path, columns=["track_id", "object_category", "timestep", "position_x", "position_y",
                                         "scenario_id", "focal_track_id"]).to_pydict()
        sid, focal = t["scenario_id"][0], t["focal_track_id"][0]
        assert path.name == f"scenario_{sid}.parquet"
        rows = {}
        for tid, cat, step, x, y in zip(t["track_id"], t["object_category"], t["timestep"], t["position_x"],
                                        t["position_y"]):
            rows.setdefault(tid, {})[step] = (x, y, cat)
        track = rows[focal]
        xy = np.array([track[s][:2] for s in sorted(track)])
        vel = xy[49] - xy[48]
        cv = xy[49] + vel * np.arange(1, 61)[:, None]
        if len(track) < 110:  # the test split: 50 observed steps only, nothing to score
            observed_only.append(sid)
            preds[sid] = {focal: (np.repeat(cv[None], 6, axis=0), np.full(6, 1 / 6))}
            continue
        fut = xy[50:110]
        modes = np.stack([fut, cv, fut + [1.0, 0.0], fut + [0.0, 2.5], cv + [3.0, 0.0], fut * 0 + xy[49]])
        preds[sid] = {focal: (modes, np.array([0.05, 0.4, 0.2, 0.15, 0.1, 0.1]))}
        for tid, steps in rows.items():
            if tid == focal or steps.get(50, (0, 0, 0))[2] != 2 or len([s for s in steps if s >= 50]) != 60:
                continue
            gx = [steps[s][0] for s in range(50, 110)]
            ann.append((sid, tid, False, gx, [steps[s][1] for s in range(50, 110)]))
        ann.append((sid, focal, True, fut[:, 0].tolist(), fut[:, 1].tolist()))
    assert len(observed_only) == 1 and len(preds) == 4
    cols = ("scenario_id", "track_id", "is_focal_track", "gt_trajectory_x", "gt_trajectory_y")
    pq.write_table(pa.table({c: [r[i] for r in ann] for i, c in enumerate(cols)}), tmp_path / "ann.parquet")
    sub = write_submission_parquet(preds, tmp_path / "real.parquet")
    problems = validate_submission_parquet(sub, read_annotations(tmp_path / "ann.parquet").focal())
    assert problems == [f"1 unexpected scenarios (not among those expected): {observed_only[0]}"]
    scored = {s: p for s, p in preds.items() if s not in observed_only}
    sub = write_submission_parquet(scored, tmp_path / "real.parquet")
    results, notes = score_submission_parquet(sub, tmp_path / "ann.parquet")
    assert results["minFDE (K=6)"] == 0.0 and results["minADE (K=6)"] == 0.0 and results["MR (K=6)"] == 0.0
    assert results["brier-minFDE (K=6)"] == pytest.approx(0.95**2)
    assert notes == []
    ref = _challenge_reference(sub, tmp_path / "ann.parquet")
    for column, value in ref.items():
        assert results[column] == pytest.approx(value, abs=1e-9), column
