"""One AV2 scenario folder -> the raw scene and its map, the two inputs of the HiVT framing."""

from __future__ import annotations

from pathlib import Path

from admbench.datasets.argoverse2.layout import scenario_files
from admbench.datasets.argoverse2.scenario import read_av2_scenario, to_raw_scene
from admbench.maps.argoverse2_archive import read_av2_map
from admbench.maps.argoverse2_map import Av2LogMap
from admbench.scene.raw import RawScene


def load_scenario_folder(folder: str | Path, split: str) -> tuple[RawScene, Av2LogMap]:
    """Read and check ``<split>/<id>/``: the scenario Parquet and its map archive (same id)."""
    files = scenario_files(folder, split)
    scenario = read_av2_scenario(files.scenario, split=split)
    return to_raw_scene(scenario), read_av2_map(files.map, scenario_id=files.scenario_id)
