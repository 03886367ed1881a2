"""The exit-status contract of every command, through the installed ``admbench`` entry point.

0: done; 1: a check ran and found problems (``submit validate``); 2: a usage error or bad input,
with one line ``admbench: error: <file>: <problem>`` on stderr (click's usage errors: its usage
and ``Error:`` lines) and never a traceback; 130: interrupted.

Each case starts the real console script in a subprocess (tests.helpers.cli), because click's
CliRunner cannot see what the entry point does with exit codes: ``submit validate`` on a bad file
exited 0 under ``admbench`` while CliRunner reported 1. A command that imports
torch costs seconds to start, so each command gets one case per status it can end with; the
variants of each error message are tested in process beside the command's own tests. The fixture
builds its tiny synthetic city and shards with the CLI too (``synth`` and ``convert`` exit 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from admbench import __version__
from tests.helpers.cli import assert_usage_error, assert_user_error, run_admbench
from tests.helpers.tiny import Tiny


@dataclass(frozen=True)
class Site(Tiny):
    """A tiny synthetic Argoverse root, its shards, and a few hostile files, in one folder."""

    @property
    def good_h5(self) -> Path:
        return self.base / "sub" / "test.h5"


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Site:
    s = Site(tmp_path_factory.mktemp("exit"))
    res = run_admbench("synth", "--out", s.root, "--scenes", 12, "--seed", 4, "--val-fraction", 0.3,
                       "--test-fraction", 0.2)
    assert res.code == 0 and res.err == "", res
    res = run_admbench("convert", "--root", s.root, "--maps", s.maps, "--out", s.shards, "--format", "parquet")
    assert res.code == 0 and res.err == "" and "manifest.json" in res.out, res
    (s.base / "empty").mkdir()
    (s.base / "not.h5").write_bytes(b"this is not HDF5\n")
    (s.base / "garbage.pt").write_bytes(bytes(range(256)) * 4)
    bad = s.base / "bad" / "val" / "data" / "5.csv"
    bad.parent.mkdir(parents=True)
    bad.write_text("TIMESTAMP,TRACK_ID\n1,2\n")
    return s


# -- the group ------------------------------------------------------------------------------------


def test_version_and_help_exit_0() -> None:
    res = run_admbench("--version")
    assert res.code == 0 and __version__ in res.out, res
    res = run_admbench("--help")
    assert res.code == 0 and "Commands:" in res.out and "submit" in res.out, res


def test_unknown_command_and_option_exit_2() -> None:
    assert_usage_error(run_admbench("no-such-command"), "No such command 'no-such-command'")
    assert_usage_error(run_admbench("models", "--no-such-option"), "--no-such-option")
    assert_usage_error(run_admbench("bench", "no-such-bench"), "No such command 'no-such-bench'")


# -- one command at a time, in the order of the data flow -----------------------------------------


def test_synth(site: Site) -> None:  # exit 0: the fixture
    out = site.base / "s2"
    assert_user_error(run_admbench("synth", "--out", out, "--scenes", 4, "--val-fraction", 0.8,
                                   "--test-fraction", 0.5), "--val-fraction + --test-fraction", "exceeds 1")
    assert not out.exists()  # nothing half-written
    assert_usage_error(run_admbench("synth", "--out", out, "--scenes", 0), "--scenes")


def test_maps(site: Site) -> None:
    res = run_admbench("maps", "info", "--maps", site.maps, "--json")
    assert res.code == 0, res
    assert {line.split('"city": "')[1][:3] for line in res.out.splitlines()} == {"PIT", "MIA"}
    assert_user_error(run_admbench("maps", "info", "--maps", site.base / "empty"), site.base / "empty",
                      "no complete city")
    assert_usage_error(run_admbench("maps", "query", "--maps", site.maps, "--city", "NYC", "--x", 0, "--y", 0),
                       "--city")


def test_convert(site: Site) -> None:  # exit 0: the fixture
    missing = site.base / "no-such-root"
    assert_user_error(run_admbench("convert", "--root", missing, "--maps", site.maps, "--out", site.base / "o"),
                      missing, "no such file or directory")
    assert_usage_error(run_admbench("convert"), "convert needs --root, --maps and --out")


def test_inspect(site: Site) -> None:
    res = run_admbench("inspect", site.shards)
    assert res.code == 0 and "total: 12 scenes" in res.out, res
    bad = site.base / "bad" / "val" / "data" / "5.csv"
    assert_user_error(run_admbench("inspect", bad), bad, "bad header")
    assert_user_error(run_admbench("inspect", site.base / "nope.csv"), site.base / "nope.csv", "no such file")


def test_models() -> None:
    res = run_admbench("models")
    assert res.code == 0 and res.out.startswith("adm ") and "estimator" in res.out, res


def test_train(site: Site) -> None:
    empty = site.base / "empty"
    assert_user_error(run_admbench("train", "--shards", empty, "--out", site.base / "run", "--max-steps", 1),
                      empty, "no manifest.json")
    assert not (site.base / "run" / "stage1.pt").exists()


def test_eval(site: Site) -> None:
    garbage = site.base / "garbage.pt"
    assert_user_error(run_admbench("eval", "--checkpoint", garbage, "--shards", site.shards), garbage,
                      "not a readable checkpoint")
    import torch

    from admbench.models.checkpoint import save_checkpoint
    from tests.helpers.train import TinyConfig, TinyModel

    model = TinyModel(TinyConfig(hidden=6))
    flipped = save_checkpoint(site.base / "flipped.pt", {"model_name": "tiny", "model_config": {},
                                                         "model_state": model.state_dict(), "stage": 2})
    raw = bytearray(flipped.read_bytes())
    at = bytes(raw).find(model.estimator.weight.detach().numpy().tobytes())
    raw[at + 9] ^= 0x10  # one bit of the weights (a reader that checked nothing loaded and evaluated it, exit 0)
    flipped.write_bytes(bytes(raw))
    assert torch.load(flipped, weights_only=True)["model_name"] == "tiny"  # torch does not notice
    assert_user_error(run_admbench("eval", "--checkpoint", flipped, "--shards", site.shards), flipped,
                      "checkpoint is corrupt")


def test_table(site: Site) -> None:
    assert_user_error(run_admbench("table", "accuracy", "--checkpoint", "=x", "--shards", site.shards,
                                   "--out", site.base / "tables"), "'=x'", "NAME=PATH")
    assert_usage_error(run_admbench("table", "no-such-table"), "no-such-table")


def test_submit_write_then_validate(site: Site) -> None:
    """Writing exits 0; validating exits 0 for a good file, 1 for each kind of defect, 2 for no file."""
    res = run_admbench("submit", "--checkpoint", "cv", "--shards", site.shards, "--split", "test",
                       "--out", site.good_h5, "--device", "cpu")
    assert res.code == 0 and site.good_h5.is_file(), res
    res = run_admbench("submit", "validate", site.good_h5, "--shards", site.shards, "--split", "test")
    assert res.code == 0 and "valid (all 2 sequences of 'test')" in res.out, res
    # a check that finds problems: exit 1, each problem on stdout, named by file
    res = run_admbench("submit", "validate", site.good_h5, "--shards", site.shards, "--split", "val")
    assert res.code == 1 and f"{site.good_h5}: " in res.out and "unexpected sequence ids" in res.out, res
    res = run_admbench("submit", "validate", site.base / "not.h5")
    assert res.code == 1 and "not a readable HDF5 file" in res.out and "Traceback" not in res.err, res


def test_submit_bad_input(site: Site) -> None:
    assert_user_error(run_admbench("submit"), "needs --checkpoint")
    assert_usage_error(run_admbench("submit", "validate"), "Missing argument 'FILE'")


def test_render(site: Site) -> None:
    out = site.base / "scene.png"
    assert_user_error(run_admbench("render", "--checkpoint", "cv", "--shards", site.shards, "--scene", 10**9,
                                   "--out", out), site.shards, "not in split")
    assert not out.exists()


def test_bench(site: Site) -> None:
    assert_user_error(run_admbench("bench", "inference", "--hidden", 16, "--actors", 5, "--lanes", 10, "--sampler",
                                   "adm-7", "--threads", 1), "adm runs gamma = 5 steps, not 7")


def test_demo_reproduce_spread(site: Site) -> None:
    assert_usage_error(run_admbench("demo", "--out", site.base / "not.h5"), "is a file")
    assert_usage_error(run_admbench("reproduce", "--root", site.base / "nope"), "does not exist")
    assert_usage_error(run_admbench("spread", site.base / "nope", "--out", site.base / "spread"), "does not exist")


# -- the entry point itself (in process: no command to start) ---------------------------------------


def test_main_exits_with_the_command_status(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import click

    from admbench.cli import main
    from admbench.commands import models as models_cmd
    from admbench.errors import AdmbenchError

    def code_of(argv: list[str]) -> int:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        return int(exc.value.code or 0)

    assert code_of(["--version"]) == 0
    for raised, code, line in ((KeyboardInterrupt(), 130, "admbench: interrupted"),
                               (AdmbenchError("broken", "x.csv"), 2, "admbench: error: x.csv: broken"),
                               (click.exceptions.Exit(1), 1, "")):
        def boom(*_a: object, raised: BaseException = raised, **_k: object) -> None:
            raise raised

        monkeypatch.setattr(models_cmd.models, "callback", boom)
        capsys.readouterr()
        assert code_of(["models"]) == code
        assert capsys.readouterr().err.strip() == line

