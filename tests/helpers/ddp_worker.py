"""The torchrun worker of tests/test_ddp.py: trains the tiny model of :mod:`tests.helpers.train` with DDP.

Run from the repository root as a module (no ``sys.path`` tricks needed)::

    python -m torch.distributed.run --nproc_per_node 2 --standalone -m tests.helpers.ddp_worker OUT JOB...

where each JOB is ``STAGE:MAX_STEPS[:resume]`` (MAX_STEPS ``none`` for a full epoch).
"""

from __future__ import annotations

import sys
from pathlib import Path

from tests.helpers.train import MemoryLoader, install_fake_zoo, make_scenes


def _ddp_main(out: str, jobs: list[str]) -> None:
    """One torchrun worker: run ``jobs`` ("STAGE:MAX_STEPS[:resume]") in one process group on 16 scenes
    (sharded by rank); append each job's losses to OUT/losses-stage{k}-rank{r}.jsonl."""
    import torch.distributed as dist

    install_fake_zoo()
    dist.init_process_group("gloo")  # owned by the caller: train() must join it, not re-create it
    rank, world = dist.get_rank(), dist.get_world_size()
    try:
        _run_jobs(out, jobs, rank, world)
    finally:  # an exception must not leave gloo threads alive into interpreter exit (SIGABRT there)
        import gc

        gc.collect()
        dist.destroy_process_group()


def _run_jobs(out: str, jobs: list[str], rank: int, world: int) -> None:
    import json

    from admbench.training import train

    for job in jobs:
        stage_s, max_s, *flag = job.split(":")
        stage, resume = int(stage_s), flag == ["resume"]
        loader = MemoryLoader(make_scenes(16), batch_size=2, seed=3, rank=rank, world_size=world)
        val = MemoryLoader(make_scenes(4, seed=1), batch_size=4, shuffle=False) if rank == 0 else None
        init = str(Path(out) / "stage1.pt") if stage == 2 and not resume else None
        result = train(None, out, stage=stage, model="tiny" if stage == 1 else None, init_from=init, resume=resume,
                       config={"epochs": 1, "max_steps": None if max_s == "none" else int(max_s),
                               "checkpoint_every": 2, "num_threads": 1},
                       train_loader=loader, val_loader=val)
        with open(Path(out) / f"losses-stage{stage}-rank{rank}.jsonl", "a") as fh:
            fh.write(json.dumps(result.losses) + "\n")


if __name__ == "__main__":
    _ddp_main(sys.argv[1], sys.argv[2:])
