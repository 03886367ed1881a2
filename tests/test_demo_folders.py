"""The demo's folders: each dataset and profile has its own, a folder records the run that made it and
is never reused for another, and every refusal comes before anything is written. The pipeline itself
is replaced by a recorder (the whole demo takes minutes: tests/test_demo.py)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from admbench.errors import AdmbenchError
from admbench.pipeline import origin, runner
from admbench.pipeline.profiles import PROFILES


def invoke(args: list[str], code: int = 0) -> Any:
    from click.testing import CliRunner

    from admbench.cli import cli

    res = CliRunner().invoke(cli, args)
    assert res.exit_code == code, (res.output, res.stderr, res.exception)
    return res


def _tree(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")}


@pytest.fixture()
def ran(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """Each run the pipeline would have made (its profile and folder), without making it."""
    calls: list[dict[str, Any]] = []

    def fake(prof: Any, root: Path, maps: Path, out: Path, work: Path, *a: Any, **k: Any) -> Any:
        calls.append({"profile": prof.name, "work": work})
        raise SystemExit(0)

    monkeypatch.setattr(runner, "_run", fake)
    return calls


def test_each_dataset_and_profile_has_its_own_default_folder(tmp_path: Path, ran: list[dict[str, Any]],
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    for args in ([], ["--quick"], ["--dataset", "av2"], ["--dataset", "av2", "--quick"]):
        invoke(["demo", *args])
    assert [(c["profile"], str(c["work"])) for c in ran] == [
        ("demo", "admbench-demo"), ("demo-quick", "admbench-demo-quick"), ("demo-av2", "admbench-demo-av2"),
        ("demo-av2-quick", "admbench-demo-av2-quick")]
    recorded = {p.parent.parent.name: json.loads(p.read_text())["profile"]
                for p in tmp_path.glob("*/.pipeline/origin.json")}
    assert recorded == {f"admbench-{name}": name for name in ("demo", "demo-quick", "demo-av2", "demo-av2-quick")}
    invoke(["demo", "--quick"])  # the same run again: its folder is reused
    assert ran[-1]["profile"] == "demo-quick"


def test_a_folder_of_another_run_is_refused_before_anything_is_written(tmp_path: Path,
                                                                       ran: list[dict[str, Any]]) -> None:
    out = tmp_path / "demo"
    invoke(["demo", "--quick", "--out", str(out)])
    (out / "data").mkdir()
    (out / "data" / "city.txt").write_text("the AV1 city")
    before = _tree(out)
    for args in (["--dataset", "av2", "--quick"], ["--quick", "--seed", "3"], []):
        res = invoke(["demo", *args, "--out", str(out)], code=2)
        assert res.stderr.count("\n") == 1 and "--work" not in res.stderr, res.stderr
        assert "another run (profile demo-quick" in res.stderr and "use another --out, or --fresh" in res.stderr
        assert _tree(out) == before
    assert len(ran) == 1
    invoke(["demo", "--dataset", "av2", "--quick", "--out", str(out), "--fresh"])  # asked for: replaced
    assert ran[-1]["profile"] == "demo-av2-quick"
    assert json.loads((out / ".pipeline" / "origin.json").read_text())["profile"] == "demo-av2-quick"


def test_steps_that_record_no_origin_are_refused_for_a_synthetic_run(tmp_path: Path,
                                                                   ran: list[dict[str, Any]]) -> None:
    out = tmp_path / "old"
    (out / ".pipeline").mkdir(parents=True)
    (out / ".pipeline" / "synth.json").write_text("{}")
    before = _tree(out)
    res = invoke(["demo", "--out", str(out)], code=2)
    assert "do not record what made them" in res.stderr and "--out" in res.stderr and "--work" not in res.stderr
    assert _tree(out) == before and not ran


def test_a_stored_plan_of_another_seed_is_refused_before_anything_is_written(tmp_path: Path,
                                                                           ran: list[dict[str, Any]]) -> None:
    work = tmp_path / "work"
    (work / ".pipeline").mkdir(parents=True)
    (work / ".pipeline" / "plan.json").write_text(json.dumps({"mode": "pinned", "seed": 7}))
    before = _tree(work)
    with pytest.raises(AdmbenchError, match="seed 7 .* use another --work"):
        runner.run_pipeline(tmp_path / "root", tmp_path, tmp_path / "out", work=work, profile="real-mini")
    assert _tree(work) == before and not (tmp_path / "out").exists() and not ran


def test_origin_names_what_makes_a_run() -> None:
    prof = PROFILES["real-mini"]
    a = origin.describe(prof, Path("/data/av1"), 0, None, None, None)
    assert a != origin.describe(prof, Path("/data/av1"), 0, None, 1, 2)  # a smoke cut is another run
    assert a != origin.describe(prof, Path("/data/other"), 0, None, None, None)
    assert a != origin.describe(prof, Path("/data/av1"), 0, 3600.0, None, None)


def test_run_time_counts_reused_steps_with_their_time_then() -> None:
    from admbench.pipeline.report import _threads, title_line

    recs = [runner.StepRecord("synth", 30.0, "reused"), runner.StepRecord("train", 300.0, "reused"),
            runner.StepRecord("report", 0.5, "ran")]
    assert runner.run_seconds(recs, 2.0) == 332.0
    assert [_threads(1), _threads(2)] == ["1 torch thread", "2 torch threads"]
    assert "SMOKE TEST" in title_line(PROFILES["demo-quick"]) and "not results" in title_line(PROFILES["demo-quick"])
    assert "SMOKE" in title_line(PROFILES["demo-av2-quick"]) and "SMOKE" not in title_line(PROFILES["demo"])
    assert runner.shrunk_profile(PROFILES["real-mini"], 2).smoke


@pytest.mark.slow  # the whole pipeline at its smallest (one step per training, two scenes a table): ~1 min
def test_a_smoke_run_and_its_rerun(tmp_path: Path) -> None:
    from admbench.pipeline import run_pipeline

    said: list[str] = []
    kw = {"profile": "demo-quick", "max_steps": 1, "max_scenes": 2, "workers": 1, "num_threads": 1,
          "log": said.append}
    first = run_pipeline(tmp_path / "city", None, tmp_path / "out", **kw)
    report = first.report.read_text()
    assert report.splitlines()[0].startswith("# admbench pipeline report: demo-quick (SMOKE TEST")
    assert "not results" in report.splitlines()[0] and " torch threads" not in report.replace("1 torch thread,", "")
    again = run_pipeline(tmp_path / "city", None, tmp_path / "out", **kw)
    assert all(r.status == "reused" for r in again.steps)
    # the rerun reports the run's wall clock (its steps' times then), not the seconds it took to find them done
    assert again.total_seconds >= sum(r.seconds for r in first.steps) > 3 * again.invocation_seconds
    assert "steps reused from an earlier call" in again.report.read_text()
