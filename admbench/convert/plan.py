"""Planning a conversion: the inputs refused before any work, and the shards fixed by the data
(sorted ids in chunks, every P-th shard to a partition), cut into pieces when workers would idle."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from admbench.convert.options import SPLIT_ORDER, ShardTask
from admbench.datasets.registry import get_dataset


def refuse_av2_as_av1(roots: Sequence[Path]) -> None:
    """Converting Argoverse 2 data as Argoverse 1 (the default dataset) names the fix."""
    get_dataset("argoverse1").refuse_roots(roots)


def refuse_shared_scenarios(by_split: dict[str, Any]) -> None:
    """One AV2 scenario in two splits (a train/val mix-up): refused, naming both folders."""
    get_dataset("argoverse2").check_sources(by_split)


def plan_shards(seq_ids_by_split: dict[str, list[int]], shard_size: int,
                partition: tuple[int, int] = (0, 1)) -> tuple[dict[str, int], list[ShardTask]]:
    """Deterministic shards: per split sorted ids in chunks; partition I of P takes global shards k % P == I."""
    index, count = partition
    planned: dict[str, int] = {}
    mine: list[ShardTask] = []
    k = 0
    for split in SPLIT_ORDER:
        if split not in seq_ids_by_split:
            continue
        ids = sorted(seq_ids_by_split[split])
        chunks = [ids[i:i + shard_size] for i in range(0, len(ids), shard_size)]
        planned[split] = len(chunks)
        for j, chunk in enumerate(chunks):
            if k % count == index:
                mine.append(ShardTask(split, j, chunk))
            k += 1
    return planned, mine


MIN_PIECE = 32  # scenes: below this a piece's pickling costs more than the parallelism gains


def pieces_per_shard(num_shards: int, workers: int, shard_size: int) -> int:
    """Into how many pieces to cut each shard's conversion so that ``workers`` have work: 1 (the
    whole shard converted and written by one worker) once there are at least two shards per
    worker, else enough pieces for two tasks per worker, none smaller than :data:`MIN_PIECE`."""
    if workers < 2 or num_shards >= 2 * workers:
        return 1
    return max(1, min(-(-2 * workers // max(num_shards, 1)), shard_size // MIN_PIECE))
