"""Two-process CPU DDP (gloo) under torchrun: checkpoints, finite losses, stage 2, exact resume."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import admbench.models.checkpoint as ckpt

REPO = Path(__file__).resolve().parent.parent
WORKER = "tests.helpers.ddp_worker"  # run with -m from the repository root


def _torchrun(out: Path, *jobs: str) -> None:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone",
           "-m", WORKER, str(out), *jobs]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


def _losses(out: Path, stage: int, rank: int) -> list[list[float]]:
    lines = (out / f"losses-stage{stage}-rank{rank}.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines]


@pytest.mark.slow  # three torchrun launches of two ranks each (~70 s of CPU)
@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed not built")
def test_ddp_two_ranks_stage1_stage2_and_resume(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tests.helpers.train import FAKE_ZOO

    monkeypatch.setattr(ckpt, "_zoo", lambda: FAKE_ZOO)
    straight, resumed = tmp_path / "straight", tmp_path / "resumed"
    _torchrun(straight, "1:none", "2:none")  # stage 1, then stage 2 from its checkpoint, in one group
    data = ckpt.load_checkpoint(straight / "stage1.pt", expect_stage=1)
    assert data["world_size"] == 2 and len(data["rng"]) == 2 and data["step"] == 4
    full = [_losses(straight, 1, r)[0] for r in (0, 1)]
    assert all(len(x) == 4 and all(math.isfinite(v) for v in x) for x in full)
    assert full[0] != full[1]  # each rank trained on its own shard
    written = {p.name for p in straight.iterdir() if not p.name.startswith(("losses-", ".stage"))}  # not locks
    assert written == {"config.json"} | {f"stage{k}{s}" for k in (1, 2) for s in (".pt", "-best.pt")} | {
        f"metrics-stage{k}.{e}" for k in (1, 2) for e in ("jsonl", "csv")}  # rank 0 alone wrote, nothing half-done

    # stage 2 from the DDP stage-1 checkpoint: the frozen denoiser has no gradients, DDP must cope
    s1, s2 = data["model_state"], ckpt.load_checkpoint(straight / "stage2.pt", expect_stage=2)["model_state"]
    assert all(torch.equal(s1[k], s2[k]) for k in s1 if k.startswith("denoiser."))

    # killed after 2 steps, resumed: every rank continues its own stream exactly
    _torchrun(resumed, "1:2")
    _torchrun(resumed, "1:none:resume")
    for r in (0, 1):
        first, second = _losses(resumed, 1, r)
        assert first + second == full[r]
    a = ckpt.load_checkpoint(resumed / "stage1.pt")["model_state"]
    assert all(torch.equal(v, data["model_state"][k]) for k, v in a.items())
