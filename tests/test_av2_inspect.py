"""``admbench inspect`` on raw Argoverse 2 data: counts per split, cities, focal-track completeness and
map checks, on the real scenarios and modified copies."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from click.testing import CliRunner

from admbench.cli import cli
from admbench.datasets.argoverse2.scenario import seq_id_of
from tests.av2_support import real_av2_root
from tests.test_av2_gaps import END, gapped_copy


def _inspect(*args: object):
    return CliRunner().invoke(cli, ["inspect", *map(str, args)])


def test_real_root() -> None:
    result = _inspect(real_av2_root())
    assert result.exit_code == 0, result.output
    assert "Argoverse 2 raw input, 4 split(s), 4 scenarios read and checked" in result.output
    assert "cities               washington-dc 1" in result.output
    assert "1 complete (50 steps), 0 with gaps" in result.output  # the test split's observed window


def test_gaps_maps_and_problems(tmp_path: Path) -> None:
    root, path = gapped_copy(tmp_path, "train", END)
    _, now_path = gapped_copy(tmp_path / "b", "val", [49])
    shutil.copytree(now_path.parent, root / "val" / now_path.parent.name)
    archive = next(path.parent.glob("log_map_archive_*.json"))
    doc = json.loads(archive.read_text())
    for lane in doc["lane_segments"].values():
        lane.pop("centerline")
    archive.write_text(json.dumps(doc))
    result = _inspect(root)
    assert result.exit_code == 0, result.output
    assert "0 complete (110 steps), 1 with gaps (0 without step 49" in result.output
    assert "1 with gaps (1 without step 49" in result.output
    assert "1 with lanes lacking centerline" in result.output
    one = _inspect(root, "--scene", seq_id_of(path.parent.name))
    assert one.exit_code == 0 and "scenarios            1" in one.output
    # a broken scenario: exit 2 at once, or listed after the summary with --verify
    (root / "val" / now_path.parent.name / now_path.name).write_bytes(b"broken")
    assert _inspect(root).exit_code == 2
    verified = _inspect(root, "--verify")
    assert verified.exit_code == 2 and "rejected scenarios   1" in verified.output
    assert "not a readable Parquet file" in verified.output


def test_same_scenario_in_two_splits(tmp_path: Path) -> None:
    copy = tmp_path / "av2"
    shutil.copytree(real_av2_root() / "train", copy / "train")
    shutil.copytree(real_av2_root() / "train", copy / "val")
    result = _inspect(copy)
    assert result.exit_code == 2 and "is in two splits: train and val" in result.output



def test_plain_folder_with_futures(tmp_path: Path) -> None:
    plain = tmp_path / "mine"
    for sub in (real_av2_root() / "val").iterdir():
        shutil.copytree(sub, plain / sub.name)
    result = _inspect(plain)
    assert result.exit_code == 0, result.output
    assert "1 complete (110 steps)" in result.output
