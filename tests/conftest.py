"""Shared fixtures. Real-data tests find the Argoverse pack at ../shared/data and skip without it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
# ADMBENCH_REAL_DATA points a checkout elsewhere (a git worktree) at the pack
REAL_ROOT = Path(os.environ.get("ADMBENCH_REAL_DATA", REPO.parent / "shared" / "data" / "argoverse1"))


@pytest.fixture(scope="session")
def real_root() -> Path:
    """../shared/data/argoverse1 (archives, sample, map_files), or skip the test."""
    if not (REAL_ROOT / "map_files").is_dir():
        pytest.skip(f"real Argoverse data not found at {REAL_ROOT}")
    return REAL_ROOT


@pytest.fixture(scope="session")
def real_maps(real_root: Path) -> Path:
    return real_root / "map_files"
