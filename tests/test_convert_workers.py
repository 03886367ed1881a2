"""Pool workers run one torch thread each: the pool's parallelism is its processes.

With torch's default (one OpenMP thread per core in each worker) two workers on two cores
oversubscribed the CPU and made ``admbench convert`` of the real mini archives 2.6x slower
(docs/convert.md). This checks the initializer that every converter worker runs, in a worker of the
converter's own pool.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

import torch

from admbench.convert.convert import _init_worker, _mp_context
from admbench.core.workers import one_thread_per_worker


def _threads() -> int:
    return torch.get_num_threads()


def test_converter_pool_workers_run_one_torch_thread() -> None:
    with ProcessPoolExecutor(1, mp_context=_mp_context(), initializer=_init_worker, initargs=(None,)) as pool:
        pinned = pool.submit(_threads).result()
    assert pinned == 1  # torch's default here is one per core: 2 on the 2-core dev and CI machines


def test_one_thread_per_worker_ignores_initargs() -> None:
    before = torch.get_num_threads()
    try:
        one_thread_per_worker("any", 3)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
