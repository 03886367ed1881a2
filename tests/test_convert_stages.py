"""convert_files runs each file through the per-scene stages: the scenes equal convert_scene's, the
errors come in file order, and on_error="fail" names the first bad file in file order even when a
later file would fail at an earlier stage."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from admbench.convert.convert import ConvertOptions, ShardTask, convert_files, convert_scene
from admbench.datasets.argoverse2.layout import Av2SplitSource
from admbench.datasets.synth import write_synthetic_root
from admbench.errors import AdmbenchError

SKIP = ConvertOptions(dataset="argoverse2", on_error="skip", progress=False)  # as convert() spells it


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> list:
    """The train folders of a small synthetic AV2 city, two of them broken at different stages: the
    third one's map archive (read in stage 2), the fifth one's scenario Parquet (stage 1)."""
    root = tmp_path_factory.mktemp("stages") / "root"
    write_synthetic_root(root, 16, seed=3, fmt="av2")
    copy = root.parent / "broken"
    shutil.copytree(root, copy)
    refs = sorted(Av2SplitSource(copy, "train").iter_files(), key=lambda f: f.name)
    assert len(refs) >= 6
    third, fifth = Path(refs[2].name), Path(refs[4].name)
    (third / f"log_map_archive_{third.name}.json").write_text("{broken")
    parquet = fifth / f"scenario_{fifth.name}.parquet"
    parquet.write_bytes(parquet.read_bytes()[:100])
    return refs


def _task(refs: list) -> ShardTask:
    return ShardTask("train", 0, [f.seq_id for f in refs], list(refs))


def _same(a, b) -> None:
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        assert np.array_equal(va, vb) if isinstance(va, np.ndarray) else va == vb, f.name


def test_a_shard_gives_the_scenes_and_errors_of_its_files_one_by_one(folders: list) -> None:
    scenes, errors = convert_files(_task(folders), SKIP)
    assert [e["file"] for e in errors] == [folders[2].name, folders[4].name]
    assert "not valid JSON" in errors[0]["reason"] and "not a readable Parquet file" in errors[1]["reason"]
    good = [f for i, f in enumerate(folders) if i not in (2, 4)]
    assert [s.seq_id for s in scenes] == [f.seq_id for f in good]
    for scene, f in zip(scenes, good):
        _same(scene, convert_scene(b"", name=f.name, split="train", seq_id=f.seq_id, hdmap=None,
                                   radius=SKIP.radius, dataset="argoverse2"))


def test_fail_names_the_first_bad_file_in_file_order(folders: list) -> None:
    # the fifth folder fails in the first stage, before the third one's map is read; the third is named
    with pytest.raises(AdmbenchError, match=rf"rejected: .*{folders[2].name[-12:]}.*not valid JSON") as info:
        convert_files(_task(folders), dataclasses.replace(SKIP, on_error="fail"))
    assert f"scene {folders[2].seq_id} " in str(info.value)
