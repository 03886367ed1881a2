"""The floor (benchmarks/replay.py, benchmarks/floor.py) records exactly the matrix products and random
draws a call runs (forward and backward, each once, with their shapes), replays those and only those,
and ``python -m benchmarks.floor`` reports what it measured; bad options get one line and exit status 2."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from benchmarks import replay as floor
from benchmarks.replay import Draw, Product, capture

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_products_of_a_linear_forward_and_backward() -> None:
    layer = torch.nn.Linear(7, 5)
    x = torch.randn(11, 7, requires_grad=True)
    batched = (torch.randn(3, 4, 6), torch.randn(3, 6, 2))

    def call() -> None:
        layer(x).sum().backward()
        torch.bmm(*batched)

    products, draws = capture(call)
    assert draws == []
    # the forward's addmm once (not again for the linear that wraps it), then the bmm (backward runs at
    # the call's end, so its products come after in time: grad of the input and of the weight)
    fwd = [p for p in products if p.op == "aten::addmm"]
    assert fwd == [Product("aten::addmm", (11, 7), (7, 5), (5,))]
    assert Product("aten::bmm", (3, 4, 6), (3, 6, 2), None) in products
    backward = sorted((p.a, p.b) for p in products if p.op == "aten::mm")
    assert backward == sorted([((11, 5), (5, 7)), ((5, 11), (11, 7))])
    assert len(products) == 4
    assert sum(p.macs for p in products) == 11 * 7 * 5 * 3 + 3 * 4 * 6 * 2


def test_draws_of_dropout_and_noise_with_their_probability() -> None:
    x = torch.randn(9, 4)

    def call() -> None:
        torch.nn.functional.dropout(x, 0.25, training=True)
        torch.nn.functional.dropout(x, 0.25, training=False)  # no draw at evaluation
        torch.randn(3, 2)
        torch.rand(5)

    products, draws = capture(call)
    assert products == []
    assert draws == [Draw("aten::bernoulli_", (9, 4), 0.75), Draw("aten::normal_", (3, 2)),
                     Draw("aten::uniform_", (5,))]
    assert [d.elements for d in draws] == [36, 6, 5]
    assert floor.draws_ms(draws, repeats=2) > 0 and floor.draws_ms([]) == 0.0


def test_macs_count_batch_rows_inner_columns() -> None:
    assert Product("aten::mm", (4, 3), (3, 2), None).macs == 24
    assert Product("aten::baddbmm", (5, 4, 3), (5, 3, 2), (5, 4, 2)).macs == 120


def test_replay_runs_each_recorded_product(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[str, tuple[int, ...]]] = []
    real = {name: getattr(torch, name) for name in ("mm", "bmm", "addmm", "baddbmm")}

    def spy(name):  # noqa: ANN001, ANN202
        def run(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            seen.append((name, tuple(kwargs["out"].shape)))
            return real[name](*args, **kwargs)
        return run

    for name in real:
        monkeypatch.setattr(torch, name, spy(name))
    products = [Product("aten::mm", (4, 3), (3, 2), None), Product("aten::addmm", (4, 3), (3, 6), (6,)),
                Product("aten::bmm", (2, 4, 3), (2, 3, 5), None),
                Product("aten::baddbmm", (2, 4, 3), (2, 3, 5), (2, 4, 5))]
    ms = floor.replay_ms(products, repeats=2, warmup=1)
    assert ms > 0
    assert seen == [("mm", (4, 2)), ("addmm", (4, 6)), ("bmm", (2, 4, 5)), ("baddbmm", (2, 4, 5))] * 3
    assert floor.replay_ms([]) == 0.0


def test_inference_floor_reports_the_replay() -> None:
    from benchmarks.floor import inference_floor

    out = inference_floor(hidden=16, k=2, actors=5, lanes=10, repeats=1, warmup=0, slow_repeats=1,
                          samplers=("ddpm-1000", "adm-5"), threads=1)
    fl = out["floor"]
    assert list(fl["parts"]) == ["encoder", "estimator", "denoiser steps", "heads"]
    for part in fl["parts"].values():
        assert part["products"] > 0 and part["gmac"] > 0 and part["replay_ms"] > 0
        assert part["floor_ms"] == pytest.approx(part["replay_ms"] + part["draw_ms"])
    assert fl["parts"]["encoder"]["draws"] == 0  # no dropout at evaluation
    assert fl["parts"]["denoiser steps"]["draws"] > 0  # the sampler's noise
    assert fl["adm_floor_ms"] == pytest.approx(sum(v["floor_ms"] for v in fl["parts"].values()))
    assert fl["gemm_rate_gmac_s"] > 0
    res = out["results"]
    assert fl["ratio_now"] == pytest.approx(res["ddpm-1000"]["median_ms"] / res["adm-5"]["median_ms"])
    # a cheaper encoder can only raise the ratio (the numerator keeps its 1000 denoiser calls)
    assert fl["ratio_bound_replay"] >= fl["ratio_now"] - 1e-9 and fl["ratio_bound_rate"] >= fl["ratio_now"] - 1e-9


def test_inference_floor_table() -> None:
    from click.testing import CliRunner

    from benchmarks.floor import cli

    res = CliRunner().invoke(cli, ["inference", "--hidden", "16", "--actors", "5", "--lanes", "10", "--threads", "1",
                                   "--repeats", "1", "--warmup", "0", "--sampler", "adm-5"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert lines[0].startswith("machine: ") and any(line.lstrip().startswith("adm-5") for line in lines)
    start = next(i for i, line in enumerate(lines) if line.startswith("matrix products and random draws of one ADM forecast"))
    assert lines[start + 1].split()[:2] == ["part", "measured"]
    assert [line.split()[0] for line in lines[start + 2:start + 6]] == ["encoder", "estimator", "denoiser", "heads"]
    assert lines[start + 6].strip().startswith("ADM-5 floor: ")
    assert not any("DDPM-1000 / ADM-5" in line for line in lines)  # no DDPM-1000 timed, no ratio


@pytest.fixture(scope="module")
def train_shards(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six train scenes in a shard directory with its manifest."""
    from admbench.shards.write import write_shard_set
    from tests.helpers.train import make_scenes

    shards = tmp_path_factory.mktemp("shards")
    write_shard_set(shards, {"train": make_scenes(6, seed=2)}, radius=50.0)
    return shards


def test_train_floor_adds_the_step_replay_and_its_ceiling(tmp_path: Path, train_shards: Path) -> None:
    """One step's matrix products and draws replayed alone and the scenes/s ceiling they set, beside
    the row ``admbench bench train`` prints."""
    import json

    from click.testing import CliRunner

    from benchmarks.floor import cli

    res = CliRunner().invoke(cli, ["train", "--shards", str(train_shards), "--hidden", "8", "--steps", "1",
                                   "--warmup", "0", "--batch-size", "3", "--out", str(tmp_path / "b.json")])
    assert res.exit_code == 0, res.output + repr(res.exception)
    assert "| adm | 8 |" in res.output and "machine: cpu" in res.output
    (row,) = json.loads((tmp_path / "b.json").read_text())["results"]
    fl = row["floor"]
    assert fl["products"] > 0 and fl["gmac"] > 0 and fl["replay_ms"] > 0 and fl["step_scenes"] == 3
    assert fl["draws"] > 0 and fl["draw_ms"] > 0  # dropout's masks in training mode
    assert fl["scenes_per_s_ceiling"] == pytest.approx(fl["step_scenes"] / (fl["floor_ms"] / 1e3))
    assert f"ceiling {fl['scenes_per_s_ceiling']:.2f} scenes/s" in res.output


def test_bad_options_are_one_line_and_exit_2(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from benchmarks.floor import cli

    res = CliRunner().invoke(cli, ["train", "--shards", str(tmp_path), "--hidden", "8,x"])
    assert res.exit_code == 2
    assert res.output.strip().splitlines() == ["cli: error: --hidden must be comma-separated integers, "
                                               "got '8,x'"]
