"""The per-scene path: one raw file (an Argoverse 1 CSV, an Argoverse 2 scenario folder) -> a
validated Scene, through the dataset's read stages and the framing, one file at a time."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from admbench.convert import worker
from admbench.convert.options import ConvertOptions, ShardTask
from admbench.datasets.registry import get_dataset
from admbench.errors import AdmbenchError


def scene_stages(*, split: str, hdmap: Any, radius: float, dataset: str,
                 centerline: str = "json") -> list[Callable[[Any, Any], Any]]:
    """The per-scene path cut into stages, each ``stage(file, previous stage's result)``: the dataset's
    read stages (:meth:`~admbench.datasets.base.Dataset.read_stages`; Argoverse 1: parse the CSV bytes;
    Argoverse 2: read the scenario Parquet, read its map archive), then the framing, whose result is
    the validated Scene. A file meets its checks in the same order as in one pass, so each bad file
    fails with the same message."""
    from admbench.scene.frames import build_scene

    def framed(_f: Any, read: tuple[Any, Any]) -> Any:
        raw, city_map = read
        scene = build_scene(raw, city_map, split, radius=radius)
        scene.validate()
        return scene

    return [*get_dataset(dataset).read_stages(split, hdmap, centerline), framed]


def convert_scene(data: bytes, *, name: str, split: str, seq_id: int, hdmap: Any, radius: float,
                  dataset: str = "argoverse1") -> Any:
    """One CSV's bytes (AV1), or one scenario folder named ``name`` (AV2) -> a validated Scene."""
    from admbench.datasets.argoverse1.sources import ScenarioFile

    result: Any = None
    f = ScenarioFile(seq_id=seq_id, name=name, data=data)
    for stage in scene_stages(split=split, hdmap=hdmap, radius=radius, dataset=dataset):
        result = stage(f, result)
    return result


def _reason(exc: Exception) -> str:
    return str(exc) if isinstance(exc, AdmbenchError) else f"{type(exc).__name__}: {exc}"


def convert_files(task: ShardTask, options: ConvertOptions, hdmap: Any = None) -> tuple[list[Any], list[dict]]:
    """The scenes of ``task.files`` (in their order) and the rejected ones' error records.

    Each file goes through every stage of :func:`scene_stages` before the next file starts, and its
    raw bytes are released once converted; with ``on_error="fail"`` the first bad file is named and
    nothing after it is read."""
    hdmap = hdmap if hdmap is not None else worker._HDMAP
    stages = scene_stages(split=task.split, hdmap=hdmap, radius=options.radius, dataset=options.dataset,
                          centerline=options.centerline)
    scenes, errors = [], []
    files, task.files = task.files, []
    for i, f in enumerate(files):
        files[i] = None  # the shard's raw bytes go as its scenes come
        result: Any = None
        try:
            for stage in stages:
                result = stage(f, result)
        except Exception as exc:  # any failure of one file is that file's error, named with it
            if options.on_error == "fail":
                raise AdmbenchError(f"scene {f.seq_id} ({f.name}) rejected: {_reason(exc)} "
                                    "(use --on-error skip to convert the rest and list rejected scenes)") from None
            errors.append({"file": f.name, "seq_id": int(f.seq_id), "reason": _reason(exc)})
            continue
        scenes.append(result)
    return scenes, errors
