"""One compute thread per pool worker: the parallelism of a worker pool is its processes.

A converter or benchmark worker calls small torch kernels (the HiVT framing keeps each of HiVT's
roundings as its torch call). With torch's default of one OpenMP thread per core in every one of
N workers, N x cores threads contend for the cores, and OpenMP's spin-waiting between those tiny
kernels burns CPU time: on a 2-core AMD EPYC VM ``admbench convert`` of the three real mini
archives with 2 workers took 40.6 s of wall clock with torch's default and 14.6 s with ``OMP_NUM_THREADS=1``
(docs/convert.md). Every process pool that runs scene work starts its workers here.
"""

from __future__ import annotations


def one_thread_per_worker(*_: object) -> None:
    """Pin torch (intra-op) to one thread in this process; a pool initializer (any arguments ignored)."""
    import torch

    torch.set_num_threads(1)
