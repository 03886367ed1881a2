"""``python -m benchmarks.baseline`` times this checkout against another in two worker processes that
take turns, and reports both sides; the worker splits both forecasts with the same code."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow  # two worker processes, each importing torch and building models
def test_inference_side_by_side_against_itself() -> None:
    from benchmarks.baseline import inference_side_by_side

    out = inference_side_by_side(ROOT, hidden=16, k=6, actors=6, lanes=20, repeats=2, warmup=1, rounds=2,
                                 samplers=("adm-5", "ddim-3"), threads=1)
    for spec in ("adm-5", "ddim-3"):
        r = out["results"][spec]
        assert r["repeats"] == 2 and r["now_median_ms"] > 0 and r["base_median_ms"] > 0
    assert set(out["split_ms"]) == {"encoder", "estimator", "denoiser steps", "heads"}


def test_interleaved_alternates_which_side_goes_first() -> None:
    from benchmarks.baseline import interleaved

    log: list[str] = []

    class Side:
        def __init__(self, name: str) -> None:
            self.name = name

        def call(self, op: str, **kwargs: object) -> str:
            log.append(self.name)
            return f"{self.name}:{op}:{kwargs['n']}"

    out = interleaved((Side("now"), Side("base")), 3, "time", n=2)  # type: ignore[arg-type]
    assert log == ["now", "base", "base", "now", "now", "base"]
    assert out == [["now:time:2"] * 3, ["base:time:2"] * 3]


def test_a_folder_that_is_no_checkout_is_one_line_and_exit_2(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from benchmarks.baseline import cli

    res = CliRunner().invoke(cli, ["inference", "--baseline", str(tmp_path)])
    assert res.exit_code == 2
    (line,) = res.output.strip().splitlines()
    assert line.endswith(f"error: {tmp_path.resolve()}: not an admbench checkout (no admbench/__init__.py)")


def test_the_split_module_stands_alone() -> None:
    """The worker loads admbench/bench/split.py by path into another checkout's process: it may import
    nothing of admbench (or of benchmarks)."""
    import ast

    tree = ast.parse((ROOT / "admbench" / "bench" / "split.py").read_text())
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    names += [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    assert names and not [n for n in names if n.split(".")[0] in ("admbench", "benchmarks")]
