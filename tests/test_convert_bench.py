"""``admbench bench convert --dataset av2``: the floor, both convert runs and the stage profile run on
an AV2 root and the report names them (speed itself is measured by the benchmark, not here)."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner


def test_bench_convert_av2_report(tmp_path: Path) -> None:
    from admbench.bench.convert import command, format_report, run_bench
    from admbench.datasets.synth import write_synthetic_root

    root = tmp_path / "av2"
    write_synthetic_root(root, 10, seed=5, fmt="av2")
    result = run_bench([root], None, workers=1, limit=None, shard_size=4, profile_scenes=3, dataset="argoverse2")
    assert result["floor"]["scenes"] == result["viz_off"]["scenes"] == result["viz_on"]["scenes"] == 10
    assert result["floor"]["bytes"] == sum(p.stat().st_size for p in root.glob("*/*/*") if p.is_file())
    assert result["viz_off"]["startup_seconds"] >= 0 and result["profile"]["map_ms"] > 0
    text = format_report(result, "cmd")
    assert "floor: reading alone" in text and "map archive" in text and "steady/s" in text
    bad = CliRunner().invoke(command, ["--root", str(root), "--dataset", "av2", "--maps", str(root)])
    assert bad.exit_code != 0 and "drop --maps" in str(bad.exception)
