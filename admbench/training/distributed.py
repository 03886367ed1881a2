"""Where this process stands in a (possibly) distributed run, read from torchrun's environment.

``torchrun --nproc_per_node N -m admbench train ...`` sets RANK/WORLD_SIZE/LOCAL_RANK/MASTER_*;
we then join a process group (gloo on CPU, nccl on CUDA) and wrap the model in DDP.  Without
those variables everything here degrades to a single process and no collective is called.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from admbench.core.device import resolve_device


@dataclass
class DistContext:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    owns_group: bool  # we called init_process_group, so we destroy it

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @classmethod
    def from_env(cls, device: str) -> DistContext:
        world = int(os.environ.get("WORLD_SIZE", "1"))
        rank = int(os.environ.get("RANK", "0"))
        local = int(os.environ.get("LOCAL_RANK", "0"))
        dev = torch.device(resolve_device(device, local))
        owns = False
        if world > 1 and not dist.is_initialized():
            if dev.type == "cuda":
                torch.cuda.set_device(dev)
            dist.init_process_group(backend="nccl" if dev.type == "cuda" else "gloo")
            owns = True
        elif dist.is_initialized():
            world, rank = dist.get_world_size(), dist.get_rank()
        return cls(rank=rank, world_size=world, local_rank=local, device=dev, owns_group=owns)

    def min_int(self, value: int) -> int:
        """The minimum of ``value`` over ranks (so every rank runs the same number of steps)."""
        if not self.distributed:
            return value
        t = torch.tensor([value], dtype=torch.int64, device=self._comm_device)
        dist.all_reduce(t, op=dist.ReduceOp.MIN)
        return int(t.item())

    def sum_floats(self, values: list[float]) -> list[float]:
        if not self.distributed:
            return values
        t = torch.tensor(values, dtype=torch.float64, device=self._comm_device)
        dist.all_reduce(t)
        return t.tolist()

    def gather(self, obj: Any) -> list[Any]:
        """Every rank's ``obj`` (used for per-rank RNG states; in-process pickling only)."""
        if not self.distributed:
            return [obj]
        out: list[Any] = [None] * self.world_size
        dist.all_gather_object(out, obj)
        return out

    def barrier(self) -> None:
        if self.distributed:
            if self.device.type == "cuda":
                dist.barrier(device_ids=[self.device.index or 0])
            else:
                dist.barrier()

    def close(self) -> None:
        """Destroy the group we created.  Destroying it explicitly (rather than at interpreter exit)
        matters: gloo's worker threads outliving the interpreter abort the process (SIGABRT)."""
        if self.owns_group and dist.is_initialized():
            dist.destroy_process_group()

    @property
    def _comm_device(self) -> torch.device:
        return self.device if self.device.type == "cuda" else torch.device("cpu")
