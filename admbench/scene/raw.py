"""The raw scene: one forecasting CSV as arrays, before any HiVT framing."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

AV_TRACK_ID = "00000000-0000-0000-0000-000000000000"


@dataclass
class RawScene:
    """One scenario exactly as its file says, as dense arrays (AV1 CSV; AV2 via datasets.argoverse2).

    Tracks are ordered as HiVT orders actors: by first appearance (file row order) among the rows
    of the first 20 timestamps; tracks with no row there (seen only in the future) follow, by
    first appearance in the file. ``num_observed`` of them have a row in the first 20 steps.
    """

    seq_id: int
    city: str  # "MIA" | "PIT"
    source: str  # file path, or "archive.tar.gz!member"
    timestamps: np.ndarray  # float64 [T], sorted unique
    track_ids: list[str]  # [N]
    object_types: np.ndarray  # int8 [N], index into admbench.scene.OBJECT_TYPES
    positions: np.ndarray  # float64 [N, T, 2], city frame, 0 where not valid
    valid: np.ndarray  # bool [N, T]
    av_index: int
    agent_index: int
    num_observed: int  # tracks [0, num_observed) have a row among the first 20 timestamps
    # track index of each row at the last observed step (spec.now: 19 on AV1, 49 on AV2), in file
    # row order (HiVT's ``df_19``: it queries lanes and pairs lanes with actors in this order, and rows
    # within a timestamp are not sorted in real files). None = actors valid at step now in track order
    # (exact only if the file agrees).
    rows_at_now: np.ndarray | None = None  # int64 [K]
    # the dataset whose spec (admbench.scene.spec) gives H and F; AV2 adds categories and the UUID
    dataset: str = "argoverse1"
    categories: np.ndarray | None = None  # int8 [N], AV2 TrackCategory values
    scenario_id: str | None = None
