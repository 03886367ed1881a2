"""``admbench demo --dataset av2 --quick`` end to end: the synthetic Argoverse 2 city -> AV2 shards ->
ADM stage 1/2, ADM-MLP, HiVT, the student -> the tables on AV2's axis -> a validated challenge Parquet
-> renders -> report.md. Slow (about 4 minutes on the 2-core VM): ``pytest -m "not slow"`` skips it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

pytestmark = pytest.mark.slow


def test_demo_av2_quick_writes_everything(tmp_path: Path) -> None:
    from admbench.cli import cli
    from admbench.shards.shardset import ShardSet
    from admbench.submission.argoverse2_parquet import validate_submission_parquet

    out = tmp_path / "out"
    # every step of the smoke run, training fitted to half a minute, one torch thread (as tests/test_demo.py)
    res = CliRunner().invoke(cli, ["demo", "--dataset", "av2", "--quick", "--budget-minutes", "0.5", "--num-threads",
                                   "1", "--out", str(out)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "Argoverse 2 definitions" in res.output
    shards = ShardSet.open(out / "shards")
    assert (shards.options.dataset, shards.options.num_history, shards.options.num_future) == ("argoverse2", 50, 60)
    for run in ("adm", "adm-mlp", "hivt", "adm-student"):
        stages = json.loads((out / "runs" / run / "config.json").read_text())  # {"stage1": {...}, ...}
        assert stages, run
        for stage in stages.values():
            cfg = stage["model_config"]
            assert (cfg["num_history"], cfg["num_future"]) == (50, 60), run
    for name in ("inference-time", "accuracy", "ablation", "robustness", "fast-samplers"):
        table = json.loads((out / "tables" / f"{name}.json").read_text())
        assert table["rows"] and all(r.get("minFDE") is not None for r in table["rows"]), name
        assert any("Official Argoverse 2 definitions" in n for n in table["notes"]), name
    assert "minADE@FDE" in json.loads((out / "tables" / "accuracy.json").read_text())["columns"]
    report = (out / "report.md").read_text()
    assert "validation: **valid**" in report and "challenge Parquet" in report
    test = shards.load_scenes("test")
    expected = {s.scenario_id: {s.track_ids[s.agent_index]} for s in test}
    assert validate_submission_parquet(out / "submission" / "test.parquet", expected) == []
    assert sorted((out / "renders").glob("*.png"))
