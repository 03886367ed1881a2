"""Shared fixtures. Real-data tests find the Argoverse pack at ../shared/data and skip without it.

Shared helper code (toy maps, rows, scenes, tiny models, the CLI runner) is in :mod:`tests.helpers`;
test modules never import each other.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
REAL_ROOT = REPO.parent / "shared" / "data" / "argoverse1"


@pytest.fixture(scope="session")
def real_root() -> Path:
    """../shared/data/argoverse1 (archives, sample, map_files), or skip the test."""
    if not (REAL_ROOT / "map_files").is_dir():
        pytest.skip(f"real Argoverse data not found at {REAL_ROOT}")
    return REAL_ROOT


@pytest.fixture(scope="session")
def real_maps(real_root: Path) -> Path:
    return real_root / "map_files"


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """One torch thread for a module of model tests (``pytestmark = pytest.mark.usefixtures(...)``):
    tiny tensors gain nothing from two threads, and on a busy 2-core machine spinning OpenMP workers
    make each step ~20x slower."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
