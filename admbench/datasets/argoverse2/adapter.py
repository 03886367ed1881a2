"""Argoverse 2 as a :class:`~admbench.datasets.base.Dataset`: ``<split>/<scenario_id>/`` folders, each
with its scenario Parquet and its own map archive (no ``--maps``), the challenge Parquet."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from admbench.datasets.base import Dataset
from admbench.errors import AdmbenchError
from admbench.scene.spec import ARGOVERSE2


class Argoverse2(Dataset):
    spec = ARGOVERSE2
    alias = "av2"
    title = "Argoverse 2"
    metrics = "argoverse2"
    submission = "parquet"
    maps_in_scenes = True
    raw_folders = ("train", "val", "test")
    centerlines = ("json", "av2")  # the archive's own, or av2's get_lane_segment_centerline

    def check_inputs(self, roots: Sequence[Path], maps: Path | None) -> Path | None:
        if maps is not None:
            raise AdmbenchError("Argoverse 2 scenarios carry their own maps: drop --maps")
        return None

    def recognises(self, path: Path) -> bool:
        from admbench.datasets.argoverse2.layout import looks_like_av2

        return looks_like_av2(path)

    def inspect_raw(self, path: Path, *, verify: bool = False, scene: int | None = None) -> Any:
        """A root, a split folder or plain folder of scenario folders, one scenario folder."""
        from admbench.datasets.argoverse2.inspect_raw import inspect_av2_raw

        return inspect_av2_raw(path, verify=verify, scene=scene)

    def discover_sources(self, roots: Sequence[Path], splits: tuple[str, ...] | None = None) -> dict[str, Any]:
        from admbench.datasets.argoverse2.layout import discover_av2_sources

        return discover_av2_sources(list(roots), splits)

    def check_sources(self, by_split: dict[str, Any]) -> None:
        """One scenario in two splits (a train/val mix-up) would train on what it validates on: refuse,
        naming both folders."""
        seen: dict[int, Path] = {}
        for source in by_split.values():
            for sid, folder in source._index().items():
                if sid in seen:
                    raise AdmbenchError(f"scenario {Path(folder).name} is in two splits: {seen[sid]} and {folder}")
                seen[sid] = Path(folder)

    def read_stages(self, split: str, hdmap: Any, centerline: str = "json") -> list[Callable[[Any, Any], Any]]:
        """Two stages: read the scenario Parquet, then its map archive (checking the listed seq id)."""
        from admbench.datasets.argoverse2.load import ScenarioFolder
        from admbench.datasets.argoverse2.scenario import to_raw_scene

        def scenario(f: Any, _: Any) -> tuple[Any, Any]:
            folder = ScenarioFolder(f.name, split)
            return folder, to_raw_scene(folder.scenario())

        def log_map(f: Any, read: tuple[Any, Any]) -> tuple[Any, Any]:
            folder, raw = read
            city_map = folder.log_map(centerline)
            if raw.seq_id != f.seq_id:
                raise AdmbenchError(f"scenario id gives seq id {raw.seq_id}, the listing said {f.seq_id}", f.name)
            return raw, city_map

        return [scenario, log_map]

    def parse_only(self, files: list[Any], split: str) -> tuple[int, int]:
        from admbench.datasets.argoverse2.load import ScenarioFolder
        from admbench.datasets.argoverse2.scenario import to_raw_scene

        nbytes = 0
        for f in files:
            folder = ScenarioFolder(f.name, split)
            to_raw_scene(folder.scenario())
            folder.log_map()
            nbytes += folder.num_bytes
        return len(files), nbytes

    def eval_maps(self, maps: Path, centerline: str = "json") -> Any:
        """Each scenario's own map, found again in the raw root (re-framing noisy scenes only)."""
        from admbench.datasets.argoverse2.maps import ScenarioMaps

        return ScenarioMaps(maps, centerline)
