"""Resume on a different number of ranks: a run killed on 2 gloo ranks continues on 1."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import admbench.models.checkpoint as ckpt
from admbench.training.optim import CosineDecay

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.slow
@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed not built")
def test_two_ranks_resume_on_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from admbench.training import train
    from tests.helpers.train import FAKE_ZOO, MemoryLoader, make_scenes

    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--standalone",
           "-m", "tests.helpers.ddp_worker", str(tmp_path), "1:2"]  # 16 scenes, batch 2/rank: 4 steps/epoch
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    monkeypatch.setattr(ckpt, "_zoo", lambda: FAKE_ZOO)
    two = ckpt.load_checkpoint(tmp_path / "stage1.pt", expect_stage=1)
    assert (two["world_size"], two["step"], two["position"], two["total_steps"]) == (2, 2, 2, 4)

    # one rank: 8 steps per epoch; the 2 x 2 batches done are the first 4 of the single rank's epoch
    result = train(None, tmp_path, stage=1, model="tiny", resume=True,
                   config={"epochs": 1, "max_steps": 5, "checkpoint_every": 2, "num_threads": 1},
                   train_loader=MemoryLoader(make_scenes(16), batch_size=2, seed=3), val_loader=None)
    assert len(result.losses) == 1 and all(math.isfinite(v) for v in result.losses)
    one = ckpt.load_checkpoint(tmp_path / "stage1.pt", expect_stage=1)
    assert (one["world_size"], one["step"], one["position"], one["total_steps"]) == (1, 5, 5, 8)
    # the learning rate continued from the same fraction of the run, on the 1-rank schedule
    lr0 = two["optimizer"]["param_groups"][0]["initial_lr"]
    assert one["optimizer"]["param_groups"][0]["lr"] == pytest.approx(lr0 * CosineDecay(8)(5))
    assert two["optimizer"]["param_groups"][0]["lr"] == pytest.approx(lr0 * CosineDecay(4)(2))
    # the AdamW moments went on from the 2-rank state (step counter 2 + 1)
    assert float(next(iter(one["optimizer"]["state"].values()))["step"]) == 3.0
    # the weights continued from the 2-rank run, not from a fresh initialisation
    assert any(not torch.equal(one["model_state"][k], two["model_state"][k]) for k in two["model_state"])


def test_resume_refuses_other_data_on_other_world_size(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from admbench.errors import AdmbenchError
    from admbench.training import train
    from tests.helpers.train import FAKE_ZOO, MemoryLoader, make_scenes

    monkeypatch.setattr(ckpt, "_zoo", lambda: FAKE_ZOO)
    cfg = {"epochs": 1, "max_steps": 2, "checkpoint_every": 2, "num_threads": 1}
    train(None, tmp_path, stage=1, model="tiny", config=cfg,
          train_loader=MemoryLoader(make_scenes(16), batch_size=2, seed=3), val_loader=None)
    data = ckpt.load_checkpoint(tmp_path / "stage1.pt")
    data["world_size"] = 4  # as if written by 4 ranks over the same 16 scenes: 2 batches each
    ckpt.save_checkpoint(tmp_path / "stage1.pt", {k: v for k, v in data.items() if k != ckpt.DIGEST_KEY})
    with pytest.raises(AdmbenchError, match="training data changed"):
        train(None, tmp_path, stage=1, model="tiny", resume=True, config=cfg,
              train_loader=MemoryLoader(make_scenes(16), batch_size=2, seed=3), val_loader=None)
