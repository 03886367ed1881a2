"""The one progress bar of long library loops (shown only on a terminal, gone when done)."""

from __future__ import annotations

from typing import Any


def progress_bar(total: int | None, desc: str, unit: str = "scene") -> Any:
    """A tqdm bar on stderr, disabled when stderr is not a TTY (logs and CI stay clean)."""
    import sys

    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not sys.stderr.isatty(), leave=False)
