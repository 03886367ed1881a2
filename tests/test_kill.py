"""``kill -9`` of a training mid-run: its lock is free at once, and ``--resume`` ends with the weights
of an uninterrupted run (torch.equal), so the killed run lost nothing but time."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import torch

from tests.helpers.cli import entry_point
from tests.helpers.tiny import Tiny, build_tiny, cli

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> Tiny:
    return build_tiny(tmp_path_factory.mktemp("kill"), scenes=16)


def _train_args(t: Tiny, run: Path) -> list[object]:
    return ["train", "--shards", t.shards, "--out", run, "--model", "hivt", "--config", t.small_toml,
            "--epochs", 16, "--batch-size", 2, "--checkpoint-every", 1, "--num-threads", 1, "--val-split", "none"]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    from admbench.models.checkpoint import load_checkpoint

    return load_checkpoint(path)["model_state"]


def test_a_training_killed_mid_run_resumes_to_the_uninterrupted_weights(tiny: Tiny, tmp_path: Path) -> None:
    straight = tmp_path / "straight"
    assert cli(*_train_args(tiny, straight)).exit_code == 0
    killed = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen([*entry_point(), *map(str, _train_args(tiny, killed))], env=env, cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and not (killed / "stage1.pt").exists():
        time.sleep(0.01)
    time.sleep(0.3)  # a few steps past the first checkpoint, mid-write of later ones
    os.killpg(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "the training ended before it could be killed"
    from admbench.models.checkpoint import load_checkpoint

    step = load_checkpoint(killed / "stage1.pt")["step"]
    final = load_checkpoint(straight / "stage1.pt")["step"]
    assert 1 <= step < final
    res = cli(*_train_args(tiny, killed), "--resume")  # the kill left the lock file: taken over
    assert res.exit_code == 0, res.output
    a, b = _weights(straight / "stage1.pt"), _weights(killed / "stage1.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert not list(killed.glob(".*tmp-*")) and not (killed / ".stage1.lock").exists()
