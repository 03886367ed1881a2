"""CSV-like rows and the RawScene the CSV reader must produce from them, restated as a plain loop.

The frame tests compare ``build_scene`` with a loop-by-loop re-statement of HiVT's code that reads
rows in file order; the shard tests use the same rows to make realistic framed scenes. Positions
sit at city-like magnitudes (``BASE``) so float32 rounding behaves as on real data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from admbench.scene.contract import OBJECT_TYPES
from admbench.scene.raw import AV_TRACK_ID, RawScene


@dataclass
class Row:
    ts: float
    track: str
    otype: str
    x: float
    y: float


BASE = (2500.0, 1300.0)  # city-like magnitudes, so float32 rounding behaves as on real data
STAMPS = [315975941.5 + 0.1 * i + (0.013 if i % 7 == 0 else 0.0) for i in range(50)]


def raw_from_rows(rows: list[Row], seq_id: int = 1, city: str = "PIT") -> RawScene:
    """What the CSV reader produces (contract of RawScene), by a plain loop over the rows."""
    stamps = sorted({r.ts for r in rows})
    hist = set(stamps[:20])
    observed = list(dict.fromkeys(r.track for r in rows if r.ts in hist))
    rest = [t for t in dict.fromkeys(r.track for r in rows) if t not in observed]
    tracks = observed + rest
    n, t = len(tracks), len(stamps)
    pos, valid = np.zeros((n, t, 2)), np.zeros((n, t), dtype=bool)
    types = np.zeros(n, dtype=np.int8)
    for r in rows:
        i, s = tracks.index(r.track), stamps.index(r.ts)
        pos[i, s] = (r.x, r.y)
        valid[i, s] = True
        types[i] = OBJECT_TYPES.index(r.otype)
    rows19 = [tracks.index(r.track) for r in rows if len(stamps) > 19 and r.ts == stamps[19]]
    return RawScene(seq_id=seq_id, city=city, source=f"{seq_id}.csv", timestamps=np.array(stamps),
                    track_ids=tracks, object_types=types, positions=pos, valid=valid,
                    av_index=tracks.index(AV_TRACK_ID),
                    agent_index=next(i for i, r in enumerate(tracks) if types[i] == 1),
                    num_observed=len(observed), rows_at_now=np.array(rows19, dtype=np.int64))


def track(tid: str, otype: str, steps, start=(0.0, 0.0), vel=(1.0, 0.0), stamps=STAMPS) -> list[Row]:
    """Rows of one track moving at constant velocity, at the given step indices."""
    return [Row(stamps[s], tid, otype, BASE[0] + start[0] + vel[0] * s, BASE[1] + start[1] + vel[1] * s)
            for s in steps]


def interleave(*tracks: list[Row], rng: np.random.Generator | None = None) -> list[Row]:
    """Rows sorted by timestamp; within a timestamp in argument order, or shuffled with rng."""
    rows = [r for t in tracks for r in t]
    key = {id(r): (r.ts, i if rng is None else rng.random()) for i, r in enumerate(rows)}
    return sorted(rows, key=lambda r: key[id(r)])


AV = track(AV_TRACK_ID, "AV", range(50), start=(0.0, 0.0), vel=(1.0, 0.0))


def random_rows(rng: np.random.Generator, n_others: int) -> list[Row]:
    """The AV, a random AGENT and ``n_others`` random OTHERS with gaps, late starts and early ends."""
    tracks = [AV, track("agent", "AGENT", range(50), start=tuple(rng.uniform(-20, 20, 2)),
                        vel=tuple(rng.uniform(-1, 1, 2)))]
    for k in range(n_others):
        start = int(rng.integers(0, 45))
        span = np.arange(start, int(rng.integers(start + 1, 51)))
        span = span[rng.random(span.size) > rng.uniform(0, 0.4)] if span.size > 2 else span
        if span.size:
            tracks.append(track(f"t{k}", "OTHERS", span.tolist(), start=tuple(rng.uniform(-60, 60, 2)),
                                vel=tuple(rng.uniform(-2, 2, 2))))
    return interleave(*tracks, rng=rng)
