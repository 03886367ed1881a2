"""A conversion worker process's state: the HD map it was handed (with the cities the parent loaded)
and one torch thread, so that every shard it converts reuses them."""

from __future__ import annotations

from typing import Any

from admbench.core.workers import one_thread_per_worker

_HDMAP: Any = None


def _init_worker(hdmap: Any, cities: dict[str, Any] | None = None) -> None:
    """A worker's start: the map (with the cities the parent already loaded), one torch thread."""
    global _HDMAP
    _HDMAP = hdmap
    if hdmap is not None and cities:
        hdmap.install(cities)
    one_thread_per_worker()


def _load_maps() -> None:
    """Load every city of the worker's map not loaded yet (the warm-up task; a no-op when the parent
    handed them over), so the first shard does not wait."""
    if _HDMAP is None:  # AV2: every scenario brings its own map
        return
    _HDMAP.load_all()
