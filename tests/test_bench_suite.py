"""``admbench bench all``: the plan covers every benchmark the docs quote, each step runs as its own
process with its output kept, and the summary names the machine and every command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from admbench.bench.suite import Ran, Step, plan, run_step, run_suite


def test_the_plan_runs_every_benchmark_the_docs_quote(tmp_path: Path) -> None:
    steps = plan(tmp_path, quick=False)
    benches = {s.args[1] for s in steps if s.args[0] == "bench"}
    assert benches == {"synth", "convert", "loader", "inference", "samplers", "train", "eval"}
    assert [s.name for s in steps][:2] == ["input-av1-city", "input-av2-city"]  # inputs first
    assert any(s.args[:2] == ("maps", "bench") for s in steps)
    inference = next(s for s in steps if s.name == "inference")
    assert "--floor" in inference.args and inference.args[inference.args.index("--hidden") + 1] == "128"
    quick = plan(tmp_path, quick=True)
    assert next(s for s in quick if s.name == "inference").args[3] == "32"
    real = plan(tmp_path, root=tmp_path / "argoverse1")
    assert "input-av1-city" not in [s.name for s in real]
    assert next(s for s in real if s.name == "convert-av1").args[3] == str(tmp_path / "argoverse1")


def _fake(step: Step, out: Path) -> Ran:
    return Ran(step, 0 if step.name != "eval" else 3, 1.5, (1.0, 1.0, 1.0), (1.2, 1.0, 1.0), [f"{step.name} figure"])


def test_the_summary_names_the_machine_every_command_and_its_status(tmp_path: Path) -> None:
    said: list[str] = []
    ran = run_suite(tmp_path, quick=True, runner=_fake, say=said.append)
    md = (tmp_path / "summary.md").read_text()
    assert md.splitlines()[0].startswith("# admbench bench all --quick (SMOKE TEST")
    assert "- machine: " in md and " cores, python " in md
    for r in ran:
        assert f"`admbench {' '.join(r.step.args)}`" in md and f"{r.step.name} figure" in md
    assert "FAILED (exit 3)" in md
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert [s["name"] for s in doc["steps"]] == [r.step.name for r in ran] and doc["machine"]["cores"]
    assert said[0].startswith("[bench all 1/") and len(said) == 2 * len(ran)


def test_only_runs_the_named_steps_and_their_inputs(tmp_path: Path) -> None:
    ran = run_suite(tmp_path, only=("inference",), runner=_fake, say=lambda _: None)
    assert [r.step.name for r in ran] == ["input-av1-city", "input-av2-city", "convert-av1-end-to-end", "inference"]
    from admbench.errors import AdmbenchError

    with pytest.raises(AdmbenchError, match="no step infrence"):
        run_suite(tmp_path, only=("infrence",), runner=_fake)


def test_a_step_runs_as_its_own_process_with_its_output_kept(tmp_path: Path) -> None:
    from admbench import __version__

    r = run_step(Step("version", ("--version",), "the version"), tmp_path)
    assert r.code == 0 and r.seconds > 0 and any(__version__ in line for line in r.tail)
    assert (tmp_path / "version.txt").read_text().startswith("$ admbench --version\n")


def test_a_root_without_maps_is_refused_before_anything_runs(tmp_path: Path) -> None:
    from admbench.cli import cli

    res = CliRunner().invoke(cli, ["bench", "all", "--out", str(tmp_path / "o"), "--root", str(tmp_path)])
    assert res.exit_code == 2 and "no map_files folder" in res.stderr and not (tmp_path / "o").exists()


@pytest.mark.parametrize("quick", [False, True])
def test_every_step_is_a_valid_command_line(tmp_path: Path, quick: bool) -> None:
    import click

    from admbench.cli import cli

    for d in ("work/av1/map_files", "work/av2", "work/shards"):
        (tmp_path / d).mkdir(parents=True, exist_ok=True)
    for step in plan(tmp_path, quick=quick):
        ctx = click.Context(cli)
        group: click.Command = cli
        args = list(step.args)
        while isinstance(group, click.Group) and args and not args[0].startswith("-"):  # its subcommand
            _, group, args = group.resolve_command(ctx, args)
            ctx = click.Context(group, parent=ctx)
        group.make_context(step.name, args, parent=ctx)  # parses and checks every option, runs nothing
