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


@pytest.fixture(scope="session")
def tiny_site(tmp_path_factory: pytest.TempPathFactory):
    """A 12-scene synthetic Argoverse 1 root and its Parquet shards (tests.helpers.tiny), built once per
    process for the modules that only read it (tests/test_locks.py, test_odd_inputs.py, test_faults.py)."""
    from tests.helpers.tiny import build_tiny

    return build_tiny(tmp_path_factory.mktemp("tiny"))


@pytest.fixture(scope="session")
def hivt_pack(real_root: Path):
    """HiVT's reference frames of every real scene, each computed once per process
    (:class:`tests.helpers.hivt.PackReferences`; the modules using it share one xdist group)."""
    from tests.helpers.hivt import PackReferences

    return PackReferences(real_root)


# The modules that take longest (seconds of CPU, measured on the 2-core dev machine), run first: the
# suite runs on every core (pytest-xdist, ``--dist loadgroup``: one module, or one xdist_group of
# modules, on one worker), and a long module started last would leave the other workers idle meanwhile.
LONGEST_FIRST = ("test_demo.py", "test_demo_av2.py", "test_scale.py", "test_exit_clean.py", "test_frames.py",
                 "test_pyg.py", "test_ddp.py", "test_exit_status.py", "test_convert.py", "test_models_zoo.py",
                 "test_demo_folders.py", "test_kill.py", "test_scale_resume.py", "test_benchmarks_floor.py",
                 "test_hdmap.py", "test_notebook.py")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Each test without an ``xdist_group`` joins its module's group (its module fixtures are then built
    once, on one worker); modules in LONGEST_FIRST first, then the other modules holding a slow test,
    then the rest; the order within a module is kept (a stable sort), and every worker sorts alike."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))

    def rank(item: pytest.Item) -> tuple[int, int]:
        name = item.path.name
        if name in LONGEST_FIRST:
            return 0, LONGEST_FIRST.index(name)
        return (1, 0) if item.path in slow else (2, 0)

    items.sort(key=rank)


def pytest_configure(config: pytest.Config) -> None:
    """In a pytest-xdist worker: torch's threads are the worker's share of the cores. Each worker is a
    process; with torch's default (one thread per core in each) two workers on two cores wait for
    each other's OpenMP threads, and the tiny models here run several times slower."""
    workers = getattr(config, "workerinput", {}).get("workercount")
    if workers:
        import torch

        torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(workers)))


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
