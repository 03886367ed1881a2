"""``admbench inspect`` on raw inputs: a CSV, split folders, archives, roots; errors; shard delegation."""

from __future__ import annotations

import io
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from admbench.datasets.argoverse1.inspect_raw import inspect_raw
from tests.helpers.cli import main_in_process

AV = "00000000-0000-0000-0000-000000000000"
AGENT = "00000000-0000-0000-0000-000000000001"


def scene_csv(steps: int = 50, city: str = "PIT", others: int = 2, late: int = 1) -> bytes:
    """A valid scene: AV, AGENT and ``others`` OTHERS at every step, ``late`` tracks from step 30."""
    lines = ["TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME"]
    for t in range(steps):
        ts = 100.0 + 0.1 * t
        lines.append(f"{ts},{AV},AV,{t},0,{city}")
        lines.append(f"{ts},{AGENT},AGENT,0,{t},{city}")
        lines += [f"{ts},other-{k},OTHERS,{k},{k},{city}" for k in range(others)]
        if t >= 30:
            lines += [f"{ts},late-{k},OTHERS,{k},-1,{city}" for k in range(late)]
    return ("\n".join(lines) + "\n").encode()


def make_root(root: Path, bad: bool = False) -> Path:
    """train as a folder (3 scenes), test_obs as an archive (2 scenes of 20 steps)."""
    data = root / "train" / "data"
    data.mkdir(parents=True)
    (data / "1.csv").write_bytes(scene_csv(others=1))
    (data / "2.csv").write_bytes(scene_csv(others=5, city="MIA"))
    (data / "10.csv").write_bytes(scene_csv(others=3) if not bad else scene_csv(steps=49))
    with tarfile.open(root / "forecasting_test_v1.1.tar.gz", "w:gz") as tar:
        for seq_id in (7, 8):
            body = scene_csv(steps=20, late=0)
            info = tarfile.TarInfo(f"test_obs/data/{seq_id}.csv")
            info.size = len(body)
            tar.addfile(info, io.BytesIO(body))
    return root



def test_inspect_one_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "val" / "data" / "42.csv"
    path.parent.mkdir(parents=True)
    path.write_bytes(scene_csv())
    code, out, _ = main_in_process(capsys, "inspect", str(path))
    assert code == 0
    assert f"{path}: scene 42, split val" in out
    assert "city                 PIT" in out
    assert "tracks               5 (4 seen in the first 20 steps, 1 only later); AV 1, AGENT 1, OTHERS 3" in out
    assert "timestamps           50, span 4.90 s" in out
    assert f"AGENT                {AGENT}" in out and f"AV                   {AV}" in out
    # outside a split folder: the test split's 20..50 timestamps are accepted
    loose = tmp_path / "5.csv"
    loose.write_bytes(scene_csv(steps=20))
    code, out, _ = main_in_process(capsys, "inspect", str(loose))
    assert code == 0 and "scene 5, split unknown" in out and "timestamps           20" in out


def test_inspect_root_folder_and_archive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = make_root(tmp_path)
    code, out, _ = main_in_process(capsys, "inspect", str(root))
    assert code == 0, out
    assert "2 split(s), 5 scenes read and checked" in out
    _, train, test = out.split("\nsplit ")
    assert train.startswith("train -> shard split train") and test.startswith("test_obs -> shard split test")
    assert "scenes               3 (seq ids 1 .. 10)" in train
    assert "cities               MIA 1, PIT 2" in train
    assert "tracks per scene     min 4 / median 6 / max 8" in train
    assert "timestamps per scene 50 (every scene)" in train
    assert "(folder train/data)" in out and "(archive forecasting_test_v1.1.tar.gz)" in out
    assert "scenes               2 (seq ids 7 .. 8)" in test and "timestamps per scene 20 (every scene)" in test
    code, out, _ = main_in_process(capsys, "inspect", str(root / "forecasting_test_v1.1.tar.gz"))
    assert code == 0 and "1 split(s), 2 scenes" in out
    code, out, _ = main_in_process(capsys, "inspect", str(root / "train"))
    assert code == 0 and "1 split(s), 3 scenes" in out


def test_inspect_one_scene_of_a_root(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = make_root(tmp_path)
    code, out, _ = main_in_process(capsys, "inspect", str(root), "--scene", "8")
    assert code == 0
    assert f"{root / 'forecasting_test_v1.1.tar.gz'}!test_obs/data/8.csv: scene 8, split test" in out
    code, _, err = main_in_process(capsys, "inspect", str(root), "--scene", "99")
    assert code == 2 and "no scenario 99 in train, test" in err


def test_bad_input_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = make_root(tmp_path, bad=True)
    code, out, err = main_in_process(capsys, "inspect", str(root))
    assert code == 2 and out == ""
    assert err.strip().count("\n") == 0
    assert err.startswith(f"admbench: error: {root / 'train' / 'data' / '10.csv'}: 49 unique timestamps")
    # --verify reads on, prints the summary, lists the bad scene, then exits 2
    code, out, err = main_in_process(capsys, "inspect", str(root), "--verify")
    assert code == 2
    assert "scenes               2 (seq ids 1 .. 2)" in out and "rejected scenes      1" in out
    assert "1 scene(s) rejected; first: " in err and "10.csv: 49 unique timestamps" in err
    code, _, err = main_in_process(capsys, "inspect", str(tmp_path / "nothing"))
    assert code == 2 and "nothing: no such file or directory" in err
    other = tmp_path / "notes.txt"
    other.write_text("x")
    code, _, err = main_in_process(capsys, "inspect", str(other))
    assert code == 2 and "not a .tar.gz archive or a folder" in err


def test_subprocess_exit_status(tmp_path: Path) -> None:
    bad = tmp_path / "3.csv"
    bad.write_bytes(scene_csv().replace(b"AGENT", b"CAR", 1))
    out = subprocess.run([sys.executable, "-m", "admbench", "inspect", str(bad)], capture_output=True, text=True)
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.strip() == f"admbench: error: {bad}: line 3: unknown OBJECT_TYPE 'CAR' (expected one of AV, AGENT, OTHERS)"


def test_manifest_directory_is_delegated(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import admbench.shards.inspect as shard_inspect

    calls = []

    def fake(path: Path, verify: bool, scene: int | None) -> str:
        calls.append((path, verify, scene))
        return "shard summary"

    monkeypatch.setattr(shard_inspect, "inspect_shards", fake)
    (tmp_path / "manifest.json").write_text("{}")
    code, out, _ = main_in_process(capsys, "inspect", str(tmp_path), "--verify", "--scene", "3")
    assert code == 0 and out == "shard summary\n" and calls == [(tmp_path, True, 3)]


@pytest.mark.realdata
def test_inspect_real_test_archive(real_root: Path) -> None:
    report = inspect_raw(real_root / "forecasting_test_mini.tar.gz", progress=False)
    assert not report.problems
    assert "scenes               208" in report.text and "cities               MIA 120, PIT 88" in report.text
    assert "timestamps per scene 20 (every scene)" in report.text
    one = inspect_raw(real_root / "forecasting_sample" / "data" / "3861.csv").text
    assert "scene 3861, split sample" in one and "timestamps           50" in one


def _shards(root: Path) -> Path:
    """A small shard folder (train in two Parquet + MCAP shards) written with its manifest."""
    import numpy as np

    from admbench.models.random_scene import random_scene
    from admbench.shards.write import write_shard_set

    rng = np.random.default_rng(0)
    scenes = [random_scene(rng, num_actors=3, num_lanes=4, seq_id=i) for i in range(4)]
    write_shard_set(root, {"train": scenes}, radius=50.0, shard_size=2, formats=("parquet", "mcap"))
    return root


def _error_line(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    """``admbench ARGS`` (``admbench.cli.main`` in this process) must fail as bad input does: exit 2,
    one line, no traceback (the installed script's exit statuses are tests/test_exit_status.py's)."""
    capsys.readouterr()
    code, out, err = main_in_process(capsys, *args)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert out == ""
    return lines[0]


def test_missing_or_truncated_shard_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = _shards(tmp_path / "shards")
    missing = root / "train" / "train-00001.parquet"
    missing.unlink()
    line = _error_line(capsys, "inspect", str(root))
    assert line == f"admbench: error: {missing}: listed in {root / 'manifest.json'} but missing"
    root = _shards(tmp_path / "again")
    cut = root / "train" / "train-00000.mcap"
    size = cut.stat().st_size
    cut.write_bytes(cut.read_bytes()[:100])
    for args in (("inspect", str(root)), ("inspect", str(root), "--verify")):
        line = _error_line(capsys, *args)
        assert line == f"admbench: error: {cut}: 100 bytes, the manifest says {size} (truncated or modified)"


def test_damaged_shard_of_the_right_size_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = _shards(tmp_path / "shards")
    victim = root / "train" / "train-00000.parquet"
    victim.write_bytes(bytes(victim.stat().st_size))  # zeros: the summary's own read fails
    code, out, err = main_in_process(capsys, "inspect", str(root))
    assert code == 2 and out == ""
    assert err.startswith(f"admbench: error: {victim}: unreadable parquet shard (") and err.count("\n") == 1
    code, out, err = main_in_process(capsys, "inspect", str(root), "--verify")
    assert code == 2 and "1 of 4 shard files failed verification" in err and f"{victim}: sha256 differs" in err


def test_unfinished_conversion_is_inspected_as_shards(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = _shards(tmp_path / "shards")
    (root / "manifest.json").unlink()
    (root / ".convert").mkdir()
    (root / ".convert" / "run.json").write_text('{"inputs": {"roots": ["r"], "maps": "m"}}')
    code, out, err = main_in_process(capsys, "inspect", str(root))
    assert code == 2 and err.count("\n") == 1
    assert "did not finish" in err and f"admbench convert --root r --maps m --out {root}" in err
