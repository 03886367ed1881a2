"""The one reader of an Argoverse 2 scenario folder (``<split>/<id>/``): its two files checked, then
the scenario Parquet, then the map archive that must carry the same id.

Conversion's read stages, ``inspect``, the convert benchmark's parse-only pass and the maps that
evaluation frames noisy scenes with all read a folder through :class:`ScenarioFolder`, so a folder
meets the same checks, in the same order, with the same messages, whoever reads it.
"""

from __future__ import annotations

from pathlib import Path

from admbench.datasets.argoverse2.layout import ScenarioFiles, scenario_files
from admbench.datasets.argoverse2.scenario import Av2Scenario, read_av2_scenario, to_raw_scene
from admbench.maps.argoverse2_archive import read_av2_map
from admbench.maps.argoverse2_map import Av2LogMap
from admbench.scene.raw import RawScene


class ScenarioFolder:
    """One scenario folder of ``split``, its files checked on opening (:func:`scenario_files`); the
    scenario and the map are read when asked, each once per call (a stage of the converter reads
    one, the next stage the other)."""

    def __init__(self, folder: str | Path, split: str) -> None:
        self.files: ScenarioFiles = scenario_files(folder, split)

    def scenario(self) -> Av2Scenario:
        """``scenario_<id>.parquet``, read and checked for the folder's split."""
        return read_av2_scenario(self.files.scenario, split=self.files.split)

    def log_map(self, centerline: str = "json") -> Av2LogMap:
        """``log_map_archive_<id>.json``, whose name must carry the folder's id; ``centerline``: the
        archive's own or av2's (:func:`~admbench.maps.argoverse2_archive.read_av2_map`)."""
        return read_av2_map(self.files.map, scenario_id=self.files.scenario_id, centerline=centerline)

    @property
    def num_bytes(self) -> int:
        """The size of the two files on disk."""
        return self.files.scenario.stat().st_size + self.files.map.stat().st_size


def load_scenario_folder(folder: str | Path, split: str, centerline: str = "json") -> tuple[RawScene, Av2LogMap]:
    """Read and check ``<split>/<id>/``: the framing's two inputs, the raw scene and its map."""
    opened = ScenarioFolder(folder, split)
    return to_raw_scene(opened.scenario()), opened.log_map(centerline)
