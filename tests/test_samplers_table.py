"""`admbench table fast-samplers` end to end on random-scene shards and tiny checkpoints: every row,
the same scenes, NFE counted, seed spread, Pareto front, files on disk."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from admbench.cli import cli
from admbench.models.random_scene import random_scenes
from admbench.reports.fast_samplers import pareto_front

TINY = dict(hidden=16, num_heads=2, num_temporal_layers=1, num_global_layers=1, denoiser_layers=1, denoiser_heads=2,
            estimator_enc_width=16, estimator_dec_width=16, mlp_estimator_width=16, diffusion_steps=20)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    from admbench.shards.write import write_shard_set
    from admbench.training.distill import distill
    from admbench.training.loop import train

    root = tmp_path_factory.mktemp("fast")
    shards = root / "shards"
    parts = {"train": random_scenes(1, 12, num_actors=5, num_lanes=20), "val": random_scenes(2, 4, num_actors=5,
                                                                                             num_lanes=20)}
    for split, scenes in parts.items():
        for i, s in enumerate(scenes):
            s.split, s.seq_id = split, {"train": 0, "val": 1000}[split] + i
    write_shard_set(shards, parts, radius=50.0)  # a complete folder: every reader checks its manifest
    tc = dict(epochs=1, max_steps=1, batch_size=6, val_split=None, device="cpu", progress=False, num_threads=1)
    train(shards, root / "adm", stage=1, model="adm", model_config=TINY, config=tc)
    train(shards, root / "adm", stage=2, init_from=root / "adm" / "stage1.pt", config=tc)
    train(shards, root / "hivt", stage=1, model="hivt", model_config={k: TINY[k] for k in (
        "hidden", "num_heads", "num_temporal_layers", "num_global_layers")}, config=tc)
    distill(shards, None, root / "adm" / "stage1.pt", model_config={"distill_teacher_steps": 2}, config=tc)
    return {"root": root, "shards": shards, "stage1": root / "adm" / "stage1.pt", "stage2": root / "adm" / "stage2.pt",
            "hivt": root / "hivt" / "stage1.pt", "student": root / "adm-student" / "stage2.pt"}


def test_pareto_front() -> None:
    pts = [(1.0, 5.0), (2.0, 4.0), (3.0, 4.5), (0.5, 9.0), (2.0, 4.0), (10.0, 1.0)]
    assert pareto_front(pts) == [0, 1, 3, 4, 5]
    # the fastest row (0.5 ms) is no more accurate than a free forecast (constant velocity, 8 m): dominated
    assert pareto_front(pts, worst=8.0) == [0, 1, 4, 5]
    assert pareto_front([(0.1, float("nan")), (1.0, 2.0)], worst=8.0) == [1]


@pytest.mark.slow  # trains four tiny runs and evaluates 22 rows: ~1 min on an idle 2-core CPU, 3 min on a loaded one
def test_fast_samplers_table_has_every_row_on_the_same_scenes(run: dict[str, Path]) -> None:
    out = run["root"] / "tables"
    res = CliRunner().invoke(cli, [str(a) for a in (
        "table", "fast-samplers", "--stage1", run["stage1"], "--stage2", run["stage2"], "--hivt", run["hivt"],
        "--student", run["student"], "--shards", run["shards"], "--out", out, "--device", "cpu", "--nfes", "1,2,5,10",
        "--seeds", "1,2", "--timing-scenes", "2", "--warmup", "1", "--paper")], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    rows = [r for r in csv.DictReader((out / "fast-samplers.csv").open()) if r["source"] == "admbench (measured)"]
    got = [(r["method"], r["nfe"]) for r in rows]
    expect = [("DDPM (reference)", "20")]
    expect += [(m, str(n)) for m in ("DDIM uniform", "DDIM trailing", "DPM-Solver++(2M)") for n in (1, 2, 5, 10)]
    expect += [("ADM", "5")]
    expect += [(m, str(n)) for m in ("Gaussian prior (HiVT moments)", "anchored prior (6-means)") for n in (1, 2, 5)]
    expect += [("one-step student (IMLE)", "1"), ("HiVT (one pass)", "")]
    assert got == expect
    assert {r["scenes"] for r in rows} == {"4"} and {r["seeds"] for r in rows} == {"2"}
    for r in rows:
        assert float(r["minFDE"]) > 0 and float(r["ms"]) > 0 and float(r["ms_p90"]) >= float(r["ms"])
        assert float(r["brier-minFDE"]) >= float(r["minFDE"])
    assert float(rows[0]["minFDE_seed_sd"]) > 0  # DDPM: two seeds, two different answers
    assert rows[-1]["minFDE_seed_sd"] == "0.0"  # HiVT is deterministic
    assert (out / "fast-samplers.png").stat().st_size > 1000
    md = (out / "fast-samplers.md").read_text()
    # the front: rows more accurate than constant velocity (a free forecast) that no faster row beats
    cv = float(re.search(r"than constant velocity \(minFDE ([0-9.]+) m", md).group(1))
    beat = [(float(r["ms"]), float(r["minFDE"])) for r in rows if float(r["minFDE"]) < cv]
    front = [(float(r["ms"]), float(r["minFDE"])) for r in rows if r["pareto"] == "True"]
    assert front == [p for p in beat if not any(q[0] <= p[0] and q[1] <= p[1] and q != p for q in beat)]
    assert bool(front) == bool(beat)
    assert "Paper (published numbers" in md and "| DDIM | 5 |" in md
    assert (run["stage1"].parent / "anchors.pt").is_file()  # computed from train once, stored with the model
