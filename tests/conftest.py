"""Shared fixtures. Real-data tests find the Argoverse pack at ../shared/data and skip without it.

Shared helper code (toy maps, rows, scenes, tiny models, the CLI runner) is in :mod:`tests.helpers`;
test modules never import each other.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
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


# How to run what a plain `python -m pytest -q` skips, by the skip's reason (the summary's last line).
AV2_REFERENCE = ("pip install --no-deps av2==0.3.6 && pip install pandas universal_pathlib scipy "
                 "opencv-python-headless (as .ci/run does)")


def _skip_kind(reason: str) -> tuple[str, str]:
    """(what, how to run it) for one skip reason."""
    low = reason.lower()
    if "av2" in low and ("import" in low or "module" in low):
        return "av2 reference", AV2_REFERENCE
    if "cuda" in low or "gpu" in low:
        return "CUDA", "a machine with a CUDA GPU"
    if "real argoverse" in low:
        return "real-data", "the Argoverse pack at ../shared/data (or ADMBENCH_REAL_DATA / ADMBENCH_AV2_DATA)"
    return "other", reason


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """One line naming the tests skipped, counted by kind, and what each kind needs to run."""
    counts: dict[tuple[str, str], int] = {}
    for rep in terminalreporter.stats.get("skipped", []):
        longrepr = rep.longrepr
        reason = longrepr[2] if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)
        kind = _skip_kind(reason.removeprefix("Skipped: "))
        counts[kind] = counts.get(kind, 0) + 1
    if counts:
        parts = [f"{n} {what} test{'s' if n != 1 else ''} (need {how})" if what != "other"
                 else f"{n} other ({how})" for (what, how), n in sorted(counts.items(), key=lambda kv: -kv[1])]
        terminalreporter.write_line("skipped: " + "; ".join(parts))
