"""benchmarks.av2_map_readers times both Argoverse 2 map readers on the same archives."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from admbench.datasets.synth import write_synthetic_root
from benchmarks.av2_map_readers import main, time_readers


def test_both_readers_timed_on_the_same_archives(tmp_path: Path) -> None:
    root = tmp_path / "av2"
    write_synthetic_root(root, 4, seed=5, fmt="av2")
    files = sorted(root.glob("*/*/log_map_archive_*.json"))
    ms = time_readers(files, rounds=2)
    assert set(ms) == {"msgspec", "json"} and all(len(v) == 2 and min(v) > 0 for v in ms.values())
    result = CliRunner().invoke(main, [str(root), "--maps", "3", "--rounds", "2"])
    assert result.exit_code == 0, result.output
    assert "3 archives, 2 rounds" in result.output and "full size (249,880 archives)" in result.output


def test_a_root_without_map_archives_is_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(main, [str(tmp_path)])
    assert result.exit_code != 0 and "no <split>/<scenario>/log_map_archive_*.json here" in result.output
