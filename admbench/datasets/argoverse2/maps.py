"""The maps of Argoverse 2 scenes, found again in the raw root they were converted from.

An AV2 scenario carries its own map archive (``<split>/<scenario_id>/log_map_archive_<id>.json``), so
there is no ``map_files`` folder as in Argoverse 1. Anything that frames a converted scene again (the
history noise of ``eval --noise-std`` and the robustness table) needs that scenario's map: it takes
:class:`ScenarioMaps` of the raw root where a map container is asked for, and asks
:meth:`ScenarioMaps.for_scene` for each scene.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from admbench.datasets.argoverse2.load import ScenarioFolder
from admbench.errors import AdmbenchError
from admbench.maps.argoverse2_map import Av2LogMap
from admbench.scene.contract import Scene

CACHED_MAPS = 64  # maps kept decoded (a table reads each scene's map once per noise level and model)


class ScenarioMaps:
    """The map of every scene of an AV2 raw root (folders ``<split>/<scenario_id>/``), read on demand."""

    def __init__(self, root: str | Path, centerline: str = "json") -> None:
        self.root = Path(root)
        self.centerline = centerline  # as the shards were converted (convert --centerline)
        if not self.root.is_dir():
            raise AdmbenchError("Argoverse 2 root not found (expected <root>/<split>/<scenario_id>/)", self.root)
        self._read = lru_cache(maxsize=CACHED_MAPS)(self._load)

    def _load(self, split: str, scenario_id: str) -> Av2LogMap:
        return ScenarioFolder(self.root / split / scenario_id, split).log_map(self.centerline)

    def for_scene(self, scene: Scene) -> Av2LogMap:
        """The map of ``scene`` (an AV2 scene: its ``scenario_id`` names the folder)."""
        if scene.scenario_id is None:
            raise AdmbenchError(f"scene {scene.seq_id} has no scenario id: not an Argoverse 2 scene", self.root)
        return self._read(scene.split, scene.scenario_id)  # AV2 shard splits are the folder names
