"""Argoverse 1 as a :class:`~admbench.datasets.base.Dataset`: CSV folders or official ``.tar.gz``
archives, one ``map_files`` folder for both cities (DAC), the leaderboard h5."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from admbench.datasets.base import Dataset
from admbench.errors import AdmbenchError
from admbench.scene.spec import ARGOVERSE1


class Argoverse1(Dataset):
    spec = ARGOVERSE1
    alias = "av1"
    title = "Argoverse 1"
    metrics = "argoverse1"
    submission = "h5"
    maps_in_scenes = False
    raw_folders = ("map_files", "train", "val", "test_obs")
    drivable_area = True
    reference_metrics = True
    raw_kind = "CSV"
    reading = "CSV parse"

    def refuse_roots(self, roots: Sequence[Path]) -> None:
        """Argoverse 2 data given as Argoverse 1 (the default dataset) names the fix."""
        from admbench.datasets.argoverse2.layout import looks_like_av2

        for root in roots:
            if looks_like_av2(root):
                raise AdmbenchError("this looks like Argoverse 2 (scenario_<id>.parquet folders); add --dataset av2",
                                    root)

    def check_inputs(self, roots: Sequence[Path], maps: Path | None) -> Path | None:
        """The roots must not be Argoverse 2's; the maps are required."""
        self.refuse_roots(roots)
        if maps is None:
            raise AdmbenchError("Argoverse 1 conversion needs --maps (the map_files directory)")
        maps = Path(maps)
        if not maps.is_dir():
            raise AdmbenchError("map directory not found", maps)
        return maps

    def inspect_raw(self, path: Path, *, verify: bool = False, scene: int | None = None) -> Any:
        """A CSV, a split folder, a ``.tar.gz`` archive or a root."""
        from admbench.datasets.argoverse1.inspect_raw import inspect_raw

        return inspect_raw(path, verify=verify, scene=scene)

    def discover_sources(self, roots: Sequence[Path], splits: tuple[str, ...] | None = None) -> dict[str, Any]:
        from admbench.datasets.argoverse1.sources import discover_sources

        return discover_sources(list(roots), splits)

    def default_maps(self, root: Path) -> Path:
        return root / "map_files"

    def conversion_map(self, maps: Path | None) -> Any:
        from admbench.maps.hdmap import HDMap

        return HDMap(maps)

    def read_stages(self, split: str, hdmap: Any, centerline: str = "json") -> list[Callable[[Any, Any], Any]]:
        """One stage: parse the CSV bytes; every scene is framed with the shared HD map."""
        from admbench.datasets.argoverse1.csv_reader import read_scenario

        return [lambda f, _: (read_scenario(f.data, name=f.name, split=split, seq_id=f.seq_id), hdmap)]

    def parse_only(self, files: list[Any], split: str) -> tuple[int, int]:
        from admbench.datasets.argoverse1.csv_reader import read_scenario

        for f in files:
            read_scenario(f.data, name=f.name, split=split, seq_id=f.seq_id)
        return len(files), sum(len(f.data) for f in files)

    def eval_maps(self, maps: Path, centerline: str = "json") -> Any:
        """Both cities' maps of the ``map_files`` folder (DAC and the re-framing of noisy scenes)."""
        from admbench.maps.load import load_city_maps

        return load_city_maps(maps)
