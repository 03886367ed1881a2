"""CI integration test: ``admbench demo --quick`` end to end in a temporary directory (synthetic city ->
shards -> ADM stage 1/2, ADM-MLP, HiVT -> four tables -> validated submission -> renders -> report.md),
then a second run that reuses every finished step. Slow (minutes): ``pytest -m "not slow"`` skips it."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

TABLES = ("inference-time", "accuracy", "ablation", "robustness")

pytestmark = pytest.mark.slow
# every step of the smoke run, with its training fitted to half a minute (the pipeline is what is checked);
# one torch thread, as the demo's pinned runs take: a thread count chosen from the load average would not
# yet see the suite's other workers
DEMO = ("demo", "--quick", "--budget-minutes", "0.5", "--num-threads", "1")


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float, str]:
    from admbench.cli import cli

    out = tmp_path_factory.mktemp("demo") / "out"
    t0 = time.perf_counter()
    res = CliRunner().invoke(cli, [*DEMO, "--out", str(out)],
                             catch_exceptions=False)
    seconds = time.perf_counter() - t0
    assert res.exit_code == 0, res.output
    return out, seconds, res.output


def test_demo_quick_writes_everything(demo_dir: tuple[Path, float, str]) -> None:
    out, seconds, output = demo_dir
    report = (out / "report.md").read_text()
    assert "wrote" in output and str(out / "report.md") in output
    for name in TABLES:
        md = out / "tables" / f"{name}.md"
        assert md.is_file() and (out / "tables" / f"{name}.csv").is_file(), name
        assert f"(tables/{name}.md)" in report, name  # linked from the report
        rows = json.loads((out / "tables" / f"{name}.json").read_text())["rows"]
        assert rows and all(r.get("minFDE") is not None for r in rows), name
    assert (out / "tables" / "robustness.png").read_bytes()[:4] == b"\x89PNG"
    methods = {r["method"] for r in json.loads((out / "tables" / "accuracy.json").read_text())["rows"]}
    assert {"ADM", "ADM-MLP", "HiVT", "constant velocity"} <= methods
    # every step timed, the machine named, the submission validated
    for step in ("synth", "convert", "train adm stage 1", "train adm stage 2", "train adm-mlp stage 2",
                 "train hivt", "submission", "render"):
        assert f"| {step} | ran |" in report, step
    import os
    import platform

    import torch

    from admbench.core.provenance import cpu_name

    # the machine that ran it, as this process sees it (the demo ran in this process)
    assert f"- machine: {cpu_name()}, {os.cpu_count()} cores, " in report
    assert f"python {platform.python_version()}, torch {torch.__version__}" in report
    assert "validation: **valid**" in report
    from admbench.shards.shardset import ShardSet
    from admbench.submission.argoverse1_h5 import validate_submission

    h5 = out / "submission" / "test.h5"
    assert validate_submission(h5, ShardSet.open(out / "shards").seq_ids("test")) == []
    pngs = sorted((out / "renders").glob("*.png"))
    assert pngs and all(p.read_bytes()[:4] == b"\x89PNG" for p in pngs)
    assert list((out / "renders").glob("*.mcap"))
    print(f"demo --quick took {seconds:.0f} s")  # the CI budget is 3 minutes (not asserted: shared runners)


def test_demo_rerun_reuses_finished_steps(demo_dir: tuple[Path, float, str]) -> None:
    from admbench.cli import cli

    out, _, _ = demo_dir
    before = (out / "tables" / "accuracy.csv").read_text()
    res = CliRunner().invoke(cli, [*DEMO, "--out", str(out)],
                             catch_exceptions=False)
    assert res.exit_code == 0, res.output
    report = (out / "report.md").read_text()
    assert "| train adm stage 1 | reused |" in report and "| table accuracy | reused |" in report
    assert (out / "tables" / "accuracy.csv").read_text() == before
