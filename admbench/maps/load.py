"""Open the HD maps named on a command line."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def load_city_maps(maps: str | Path | None) -> Any:
    """The HD map container for ``maps`` (a map_files folder), or None."""
    if maps is None:
        return None
    from admbench.maps.hdmap import HDMap

    return HDMap(Path(maps))
