"""The inference benchmark and the ``admbench models`` command run and report what they promise."""

from __future__ import annotations

import json

from click.testing import CliRunner
from models_threads import one_torch_thread  # noqa: F401 - autouse fixture

from admbench.bench.inference import command, run_inference_bench
from admbench.commands.models import models


def test_inference_bench_small() -> None:
    out = run_inference_bench(hidden=16, actors=6, lanes=20, repeats=2, warmup=1,
                              samplers=("ddim-5", "adm-5"), threads=1)
    assert set(out["results"]) == {"ddim-5", "adm-5"}
    for r in out["results"].values():
        assert 0 < r["min_ms"] <= r["median_ms"] <= r["p90_ms"] and r["repeats"] == 2
    assert out["scene"]["actors"] == 6 and "cpu" in out["machine"]


def test_inference_bench_cli_and_bad_spec() -> None:
    runner = CliRunner()
    res = runner.invoke(command, ["--hidden", "16", "--actors", "5", "--lanes", "10", "--repeats", "1",
                                  "--warmup", "0", "--sampler", "adm-5", "--sampler", "ddim-2", "--threads", "1"])
    assert res.exit_code == 0, res.output
    assert "adm-5" in res.output and "x ADM" in res.output and "machine:" in res.output
    res = runner.invoke(command, ["--hidden", "16", "--sampler", "adm-7", "--threads", "1"])
    assert res.exit_code != 0


def test_models_command_lists_zoo() -> None:
    res = CliRunner().invoke(models, ["--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)
    assert list(rows) == ["adm", "adm-mlp", "ddpm", "ddim", "hivt", "cv"]
    assert rows["adm"]["stages"] == [1, 2] and rows["cv"]["parameters"] == {"total": 0}
    assert 1.55e6 < rows["adm"]["parameters"]["estimator"] < 1.65e6
    res = CliRunner().invoke(models, [])
    assert res.exit_code == 0 and "estimator 1,610,149" in res.output
