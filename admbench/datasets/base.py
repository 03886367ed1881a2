"""The :class:`Dataset` adapter: everything that differs between forecasting datasets, in one class each.

Downstream code (conversion, evaluation, submission, the pipeline, the benchmarks) asks the adapter
of a shard folder's or an option's dataset (:func:`admbench.datasets.registry.get_dataset`) instead
of comparing dataset names. The pure data (time axis, object types) is the adapter's
:class:`~admbench.scene.spec.DatasetSpec`, which lives in ``scene/`` because the scene contract
and the map readers, upstream of this room, need it too. What lives downstream of this room (the
metric definitions, the submission file) the adapter names by key: ``metrics`` picks the
definitions in :mod:`admbench.metrics.by_dataset`, ``submission`` the format in
:mod:`admbench.submission.formats`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

from admbench.scene.spec import DatasetSpec


class Dataset:
    """One dataset's raw layout, readers and conventions (subclass per dataset, registered by name)."""

    spec: ClassVar[DatasetSpec]
    alias: ClassVar[str]  # the short name of the command line (``--dataset av1``)
    title: ClassVar[str]  # "Argoverse 1": how reports name it
    metrics: ClassVar[str]  # key of its metric definitions (admbench.metrics.by_dataset)
    submission: ClassVar[str]  # key of its submission format (admbench.submission.formats)
    maps_in_scenes: ClassVar[bool]  # each scenario brings its own map (no --maps)
    raw_folders: ClassVar[tuple[str, ...]]  # the folders of an official raw root, as the demo writes them
    drivable_area: ClassVar[bool] = False  # its metrics include DAC, from the city maps given by --maps
    # the papers' tables follow its definitions, so its headline numbers carry no note on them
    reference_metrics: ClassVar[bool] = False
    raw_kind: ClassVar[str] = "files"  # what its raw files are called in throughput reports ("CSV")
    reading: ClassVar[str] = "reading"  # what reading one raw scene is called there ("CSV parse")
    centerlines: ClassVar[tuple[str, ...]] = ("json",)  # the lane centerline choices of its map reader

    @property
    def name(self) -> str:
        """The value of a shard's ``dataset`` field."""
        return self.spec.name

    # --- raw sources -------------------------------------------------------------------------------
    def refuse_roots(self, roots: Sequence[Path]) -> None:
        """Refuse roots that hold another dataset's layout, naming the fix; default: none refused."""

    def check_inputs(self, roots: Sequence[Path], maps: Path | None) -> Path | None:
        """Refuse inputs this dataset cannot convert (one line naming the path); return the maps."""
        raise NotImplementedError

    def discover_sources(self, roots: Sequence[Path], splits: tuple[str, ...] | None = None) -> dict[str, Any]:
        """``{split: source}`` under ``roots``; a source lists seq ids and streams files."""
        raise NotImplementedError

    def check_sources(self, by_split: dict[str, Any]) -> None:
        """Refuse sources that cannot be converted together (checked after listing); default: none."""

    def recognises(self, path: Path) -> bool:
        """Whether ``path`` is laid out as this dataset's raw data (``inspect`` picks the dataset by it)."""
        return False

    def inspect_raw(self, path: Path, *, verify: bool = False, scene: int | None = None) -> Any:
        """A summary of raw data at ``path`` (``.text``; ``.raise_if_problems()``): ``admbench inspect``."""
        raise NotImplementedError

    def default_maps(self, root: Path) -> Path:
        """Where the maps of a raw root are when ``--maps`` is not given."""
        return root

    # --- the per-scene path ------------------------------------------------------------------------
    def conversion_map(self, maps: Path | None) -> Any:
        """The map the converter's workers share (an HD map), or None when each scene brings its own."""
        return None

    def read_stages(self, split: str, hdmap: Any, centerline: str = "json") -> list[Callable[[Any, Any], Any]]:
        """The per-scene read path before framing, as stages ``stage(file, previous result)``; the last
        returns ``(raw_scene, city_map)``. A bad file fails with one message naming it."""
        raise NotImplementedError

    def parse_only(self, files: list[Any], split: str) -> tuple[int, int]:
        """Read ``files`` as the converter does, without framing: (scenes, raw bytes) for benchmarks."""
        raise NotImplementedError

    # --- maps for evaluation -----------------------------------------------------------------------
    def eval_maps(self, maps: Path, centerline: str = "json") -> Any:
        """The maps named by ``--maps`` for this dataset's shards (re-framing noisy scenes; DAC)."""
        raise NotImplementedError
