"""The dataset registry: a dataset is one adapter class; adding one touches its folder and the registry.

The toy dataset below is the whole of a new dataset: Argoverse 2's files under another name and a
shorter forecast horizon. Conversion, the shard readers, evaluation and the submission format take
it from the registry without a line elsewhere changed."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from admbench.datasets.argoverse2.adapter import Argoverse2
from admbench.datasets.registry import dataset_names, get_dataset, register, unregister
from admbench.errors import AdmbenchError
from admbench.scene.spec import ARGOVERSE2, DatasetSpec, dataset_spec


class Toyset(Argoverse2):
    """Argoverse 2 scenario folders read as a dataset of its own, forecasting 4 s instead of 6 s."""

    spec = DatasetSpec(name="toyset", num_history=50, num_future=40, hz=10.0, object_types=ARGOVERSE2.object_types)
    alias = "toy"
    title = "Toyset"

    def read_stages(self, split: str, hdmap: object, centerline: str = "json") -> list:
        *stages, last = super().read_stages(split, hdmap, centerline)
        steps = self.spec.num_steps

        def relabelled(f: object, read: object) -> tuple:
            raw, city_map = last(f, read)
            raw = dataclasses.replace(raw, dataset=self.name, timestamps=raw.timestamps[:steps],
                                      positions=raw.positions[:, :steps], valid=raw.valid[:, :steps])
            return raw, city_map

        return [*stages, relabelled]


@pytest.fixture(scope="module")
def toyset() -> Toyset:
    dataset = register(Toyset())
    yield dataset
    unregister(dataset.name)


@pytest.fixture(scope="module")
def av2_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from admbench.datasets.synth import write_synthetic_root

    out = tmp_path_factory.mktemp("toyset") / "raw"
    write_synthetic_root(out, 12, seed=3, fmt="av2")
    return out


def test_builtin_datasets_by_name_and_alias() -> None:
    assert dataset_names()[:2] == ("argoverse1", "argoverse2")
    assert get_dataset("av1") is get_dataset("argoverse1") and get_dataset("av2").name == "argoverse2"
    assert get_dataset("av1").submission == "h5" and get_dataset("av2").submission == "parquet"
    with pytest.raises(AdmbenchError, match="unknown dataset 'kitti'"):
        get_dataset("kitti")
    with pytest.raises(ValueError, match="already registered"):
        register(Argoverse2())


def test_inspect_picks_the_dataset_from_the_raw_layout(av2_root: Path, tmp_path: Path) -> None:
    from admbench.datasets.registry import raw_dataset

    assert raw_dataset(av2_root).name == "argoverse2" and raw_dataset(av2_root / "val").name == "argoverse2"
    assert raw_dataset(tmp_path).name == "argoverse1"  # the default dataset names what it cannot read


def test_a_registered_dataset_is_known_to_the_scene_contract(toyset: Toyset) -> None:
    assert get_dataset("toy") is toyset and dataset_spec("toy").num_future == 40
    from admbench.metrics.by_dataset import leaderboard_ks
    from admbench.submission.formats import for_dataset

    assert leaderboard_ks("toyset", 6) == (1, 6)  # Argoverse 2's definitions, as its adapter says
    assert for_dataset("toyset").key == "parquet"


def test_a_registered_dataset_converts_and_evaluates(toyset: Toyset, av2_root: Path, tmp_path: Path) -> None:
    """The toy's scenes go through convert, the verified shard reader and evaluation on its own axis."""
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.evaluation.evaluate import evaluate_checkpoint
    from admbench.shards.shardset import ShardSet

    manifest = convert([av2_root], None, tmp_path / "shards", ConvertOptions(dataset="toy", progress=False))
    assert manifest["dataset"] == "toyset" and manifest["splits"]["val"]["num_scenes"] > 0
    shardset = ShardSet.open(tmp_path / "shards")
    scene = next(iter(shardset.iter_scenes("val")))
    assert scene.dataset == "toyset" and scene.positions.shape[1] == 90
    result = evaluate_checkpoint("cv", tmp_path / "shards", "val")
    assert result.summary["dataset"] == "toyset"
    toy = result.summary["metrics"]["K=6"]
    convert([av2_root], None, tmp_path / "av2", ConvertOptions(dataset="av2", progress=False))
    av2 = evaluate_checkpoint("cv", tmp_path / "av2", "val").summary["metrics"]["K=6"]
    # the same scenes, scored at the toy's 4 s horizon: the constant-velocity end point is closer
    assert np.isfinite(toy["minFDE"]) and 0 < toy["minFDE"] < av2["minFDE"]
