"""The inference benchmark and the ``admbench models`` command report what they promise: the bench
times the very predict calls it names (sampler, steps, warm-up and repeat counts), its table is
its measurements, and a bad sampler spec is a one-line user error (exit 2), not a crash."""

from __future__ import annotations

import json
import time

import pytest
from click.testing import CliRunner

from admbench.bench.inference import command, run_inference_bench
from admbench.commands.models import models
from admbench.models.adm import DiffusionForecaster

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL_BENCH = ["--hidden", "16", "--actors", "5", "--lanes", "10", "--threads", "1"]


def test_inference_bench_times_the_predict_calls_it_names(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[str | None, int | None, int]] = []
    real = DiffusionForecaster.predict

    def spy(self, batch, k=6, actor_index=None, sampler=None, steps=None, generator=None):  # noqa: ANN001
        calls.append((sampler, steps, k))
        if sampler == "ddim":
            time.sleep(0.03)  # a known floor under every timed DDIM call
        return real(self, batch, k=k, actor_index=actor_index, sampler=sampler, steps=steps, generator=generator)

    monkeypatch.setattr(DiffusionForecaster, "predict", spy)
    out = run_inference_bench(hidden=16, k=3, actors=6, lanes=20, repeats=2, warmup=1,
                              samplers=("ddim-5", "adm-5"), threads=1)
    # one warm-up and two timed calls per sampler, in the order given, with the sampler's own steps
    assert calls == [("ddim", 5, 3)] * 3 + [("adm", None, 3)] * 3
    res = out["results"]
    assert list(res) == ["ddim-5", "adm-5"]
    assert res["ddim-5"]["steps"] == 5 and res["adm-5"]["steps"] == 5
    for r in res.values():
        assert r["repeats"] == 2 and 0 < r["min_ms"] <= r["median_ms"] <= r["p90_ms"]
    assert res["ddim-5"]["min_ms"] >= 30.0  # the timer wraps the predict call
    assert out["scene"]["actors"] == 6 and out["k"] == 3 and out["hidden"] == 16


def test_inference_bench_table_is_its_measurements() -> None:
    runner = CliRunner()
    res = runner.invoke(command, [*SMALL_BENCH, "--repeats", "2", "--warmup", "0", "--sampler", "adm-5",
                                  "--sampler", "ddim-2"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("machine: {") and "device: cpu" in lines[0]
    assert "5 actors" in lines[1]
    header = lines[2].split()
    assert header[:2] == ["sampler", "steps"] and "ADM" in header
    rows = {line.split()[0]: line.split() for line in lines[3:5]}
    assert list(rows) == ["adm-5", "ddim-2"]
    # then ADM's split per component (summing to about its median) and the load line
    split = [line for line in lines[5:] if line.strip().startswith("ADM split:")]
    assert [" ".join(line.split(":")[1].split()[:-2]) for line in split] == [
        "encoder", "estimator", "denoiser steps", "heads"]
    assert lines[-1].startswith("load average (1 min) at the end: ")
    for spec, steps in (("adm-5", "5"), ("ddim-2", "2")):
        cols = rows[spec]
        assert cols[1] == steps and cols[-1] == "2"  # steps run, timed repeats
        median, p90, low = map(float, cols[2:5])
        assert 0 < low <= median <= p90
    assert rows["adm-5"][5] == "1.00"  # ADM is the reference of the "x ADM" column
    ratio = float(rows["ddim-2"][5])
    assert ratio == pytest.approx(float(rows["ddim-2"][2]) / float(rows["adm-5"][2]), abs=0.01, rel=0.02)


@pytest.mark.parametrize("spec,message", [
    ("adm-7", "adm runs gamma = 5 steps, not 7"),
    ("ddpm-10", "ddpm runs all 1000 steps, not 10"),
    ("euler-5", "sampler spec 'euler-5' should look like"),
    ("ddim", "sampler spec 'ddim' should look like"),
])
def test_bad_sampler_spec_is_one_line_exit_2(spec: str, message: str, capsys: pytest.CaptureFixture[str]) -> None:
    from admbench.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["bench", "inference", *SMALL_BENCH, "--repeats", "1", "--warmup", "0", "--sampler", spec])
    out, err = capsys.readouterr()
    assert exc.value.code == 2, out + err
    assert err.splitlines() == [err.strip()] and err.startswith("admbench: error: ") and message in err, err
    assert "median ms" not in out  # refused before anything was timed


def test_models_command_lists_zoo() -> None:
    res = CliRunner().invoke(models, ["--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.output)
    assert list(rows) == ["adm", "adm-mlp", "ddpm", "ddim", "adm-student", "hivt", "cv"]
    assert rows["adm"]["stages"] == [1, 2] and rows["cv"]["parameters"] == {"total": 0}
    assert 1.55e6 < rows["adm"]["parameters"]["estimator"] < 1.65e6
    for row in rows.values():  # the total is the sum of the components
        parts = {k: v for k, v in row["parameters"].items() if k != "total"}
        assert sum(parts.values()) == row["parameters"]["total"]
    res = CliRunner().invoke(models, [])
    assert res.exit_code == 0
    text = res.output.splitlines()
    for name, row in rows.items():  # the table prints the same counts as the JSON
        (line,) = [ln for ln in text if ln.split()[:1] == [name]]
        assert f"{row['parameters']['total']:,} params" in line
    assert f"estimator {rows['adm']['parameters']['estimator']:,}" in res.output
