"""Pool workers run one torch thread each: the pool's parallelism is its processes.

With torch's default (one OpenMP thread per core in each worker) two workers on two cores
oversubscribed the CPU and made ``admbench convert`` of the real mini archives 2.5-3.3x slower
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


def _worker_map_state() -> dict[str, int]:
    """The cities a converter worker holds after its warm-up, with their lane counts."""
    from admbench.convert import worker as C

    C._load_maps()
    return {name: cm.num_lanes for name, cm in C._HDMAP._cities.items()}


def test_workers_start_with_the_cities_the_parent_loaded(tmp_path) -> None:
    from admbench.datasets.synth.mapfiles import write_map_files
    from admbench.maps.hdmap import HDMap

    files = [p for city in ("MIA", "PIT") for p in write_map_files(city, tmp_path)]
    hdmap = HDMap(tmp_path)
    cities = hdmap.load_all()
    assert sorted(cities) == ["MIA", "PIT"]
    for p in files:  # the worker cannot read the map again: what it holds is what it was handed
        p.unlink()
    with ProcessPoolExecutor(1, mp_context=_mp_context(), initializer=_init_worker,
                             initargs=(hdmap, cities)) as pool:
        held = pool.submit(_worker_map_state).result()
    assert held == {name: cm.num_lanes for name, cm in cities.items()}
