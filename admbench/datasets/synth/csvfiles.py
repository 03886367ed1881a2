"""Write a :class:`SceneBatch` as Argoverse 1 forecasting CSVs, one ``<seq_id>.csv`` per scene.

Why polars: its CSV writer prints float64 as the shortest round-trip decimal (the same digits as
Python's ``repr``, which is what the real logs carry, e.g. ``315971499.0250085``) at hundreds of
MB/s. The whole batch is written as one text buffer in row order (scene, timestamp, slot) and cut
into per-scene files at newline offsets, so no Python loop touches a row.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import polars as pl

from admbench.core.atomic import injected_fault
from admbench.datasets.synth.traffic import NUM_STEPS, SceneBatch
from admbench.scene.raw import AV_TRACK_ID

HEADER = b"TIMESTAMP,TRACK_ID,OBJECT_TYPE,X,Y,CITY_NAME\n"
_TYPE_NAMES = pl.Series("OBJECT_TYPE", ["AV", "AGENT", "OTHERS"], dtype=pl.String)
_ID_PREFIX = AV_TRACK_ID[:24]  # "00000000-0000-0000-0000-"


def batch_csv_texts(batch: SceneBatch, steps: int = NUM_STEPS) -> list[memoryview]:
    """The CSV rows (no header) of every scene of ``batch``, only rows of the first ``steps`` stamps."""
    b = batch.num_scenes
    n_slots = int(batch.slot.max()) + 1
    grid = np.zeros((b, steps, n_slots), dtype=bool)
    grid[batch.scene, :, batch.slot] = batch.valid[:, :steps]
    actor_at = np.zeros((b, n_slots), dtype=np.int64)
    actor_at[batch.scene, batch.slot] = np.arange(len(batch.scene))
    rb, rt, rn = np.nonzero(grid)  # C order = (scene, timestamp, slot): the real files' row order
    ra = actor_at[rb, rn]
    ids = pl.Series(np.char.add(_ID_PREFIX, np.char.zfill(batch.track_num.astype("U12"), 12)).tolist())
    frame = pl.DataFrame(
        {
            "TIMESTAMP": batch.timestamps[rb, rt],
            "TRACK_ID": ids.gather(ra),
            "OBJECT_TYPE": _TYPE_NAMES.gather(batch.kind[ra].astype(np.int64)),
            "X": batch.positions[ra, rt, 0],
            "Y": batch.positions[ra, rt, 1],
        }
    ).with_columns(pl.lit(batch.city).alias("CITY_NAME"))
    sink = io.BytesIO()
    frame.write_csv(sink, include_header=False)
    text = sink.getvalue()
    ends = np.flatnonzero(np.frombuffer(text, dtype=np.uint8) == 10) + 1
    cut = np.concatenate([[0], ends[np.cumsum(np.bincount(rb, minlength=b)) - 1]])
    view = memoryview(text)
    return [view[cut[i] : cut[i + 1]] for i in range(b)]


def write_scene_files(folder: Path, seq_ids: np.ndarray, texts: list[memoryview]) -> int:
    """Write ``<seq_id>.csv`` files (header + rows) into ``folder``; returns the bytes written.

    The caller writes into a temporary tree that is renamed whole when complete.
    """
    folder.mkdir(parents=True, exist_ok=True)
    total = 0
    for sid, text in zip(seq_ids.tolist(), texts):
        injected_fault(folder / f"{sid}.csv")
        fd = os.open(folder / f"{sid}.csv", os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            total += os.write(fd, HEADER) + os.write(fd, text)
        finally:
            os.close(fd)
    return total
