"""Shared helpers of the AV2 tests: the four real scenarios and the optional ``av2`` reference.

The real pack lives at ``../shared/data/argoverse2`` beside the checkout (one level further up
for a git worktree under ``wt/``); tests that need it, or the ``av2`` package, skip without them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
_CANDIDATES = [REPO.parent / "shared" / "data" / "argoverse2", REPO.parent.parent / "shared" / "data" / "argoverse2"]
REAL_SPLITS = ("train", "val", "test", "sample")


def real_av2_root() -> Path:
    """The folder holding train/, val/, test/, sample/ of the real AV2 scenarios, or skip."""
    for root in _CANDIDATES:
        if (root / "train").is_dir():
            return root
    pytest.skip("real Argoverse 2 scenarios not found at ../shared/data/argoverse2")


def real_cases() -> list[tuple[str, Path]]:
    """(split, scenario folder) of every real scenario, or [] without the pack."""
    for root in _CANDIDATES:
        if (root / "train").is_dir():
            return [(s, f) for s in REAL_SPLITS for f in sorted((root / s).iterdir()) if f.is_dir()]
    return []
