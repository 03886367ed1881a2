"""admbench convert: real archives and a synthetic root convert and read back the same through
pyarrow alone and mcap alone; kill -9 + resume equals an uninterrupted run; corruption, truncated
archives and bad CSVs are reported by name; partitions + merge equal a single run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from admbench.convert.convert import ConvertOptions, convert, merge, plan_shards
from admbench.errors import AdmbenchError
from admbench.maps.hdmap import HDMap
from admbench.shards.inspect import inspect_shards
from admbench.shards.mcap import read_mcap_scenes
from admbench.shards.parquet import read_parquet_shard
from tests.helpers.scenes import assert_same_scene

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A synthetic Argoverse root (train 28 / val 8 / test_obs 4 scenes) with its own maps."""
    from admbench.datasets.synth import write_synthetic_root

    root = tmp_path_factory.mktemp("synth") / "root"
    write_synthetic_root(root, 40, seed=7)
    return root


@pytest.fixture(scope="module")
def synth_map(synth: Path) -> HDMap:
    return HDMap(synth / "map_files")


def _convert(roots, maps, out, hdmap=None, partition=(0, 1), **kw):
    opts = ConvertOptions(partition=partition[0], num_partitions=partition[1], progress=False, **kw)
    return convert(roots if isinstance(roots, list) else [roots], maps, out, opts, hdmap=hdmap)


def _shard_view(manifest: dict) -> dict:
    """What must agree between two runs: per split the shards, their seq ids and file checksums."""
    return {split: {"num_scenes": s["num_scenes"], "num_errors": s["num_errors"],
                    "shards": [(sh["index"], sh["seq_ids"], {f: e["sha256"] for f, e in sh["files"].items()})
                               for sh in s["shards"]]}
            for split, s in manifest["splits"].items()}


def _all_scenes(out: Path, manifest: dict, fmt: str):
    read = read_parquet_shard if fmt == "parquet" else read_mcap_scenes
    return [s for split in manifest["splits"].values() for sh in split["shards"]
            for s in read(out / sh["files"][fmt]["name"])]


def test_plan_is_deterministic_and_partitions_cover_once() -> None:
    ids = {"train": list(range(10, 0, -1)), "val": [5, 3]}
    planned, all_tasks = plan_shards(ids, 3)
    assert planned == {"train": 4, "val": 1}
    assert [t.seq_ids for t in all_tasks] == [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10], [3, 5]]
    parts = [plan_shards(ids, 3, (i, 2))[1] for i in range(2)]
    keys = sorted((t.split, t.index) for p in parts for t in p)
    assert keys == sorted((t.split, t.index) for t in all_tasks)


@pytest.mark.realdata
def test_real_archives_convert_verify_and_read_back(real_root: Path, real_maps: Path, tmp_path: Path) -> None:
    out = tmp_path / "shards"
    roots = [real_root / "forecasting_val_mini.tar.gz", real_root / "forecasting_test_mini.tar.gz",
             real_root / "forecasting_sample"]
    manifest = _convert(roots, real_maps, out, workers=2, shard_size=128)
    assert {k: v["num_scenes"] for k, v in manifest["splits"].items()} == {"val": 396, "test": 208, "sample": 5}
    assert [s["num_scenes"] for s in manifest["splits"]["val"]["shards"]] == [128, 128, 128, 12]
    assert json.loads((out / "manifest.json").read_text()) == manifest
    text = inspect_shards(out, verify=True, scene=2645)
    assert "verify: 14 files OK" in text and "scene 2645 (sample" in text and "scene 2645 (val" not in text
    # Parquet through pyarrow alone vs MCAP through mcap + its own descriptor: the same scenes
    pq_scenes, mcap_scenes = _all_scenes(out, manifest, "parquet"), _all_scenes(out, manifest, "mcap")
    assert len(pq_scenes) == len(mcap_scenes) == 609
    for a, b in zip(pq_scenes, mcap_scenes):
        assert_same_scene(a, b)
    table = pq.read_table(out / "test" / "test-00000.parquet", columns=["seq_id", "city", "positions"])
    ids = table.column("seq_id").to_pylist()
    assert ids == manifest["splits"]["test"]["shards"][0]["seq_ids"] == sorted(ids)
    flat = table.column("positions").combine_chunks()
    while hasattr(flat, "flatten"):  # nested lists down to the float32 values
        flat = flat.flatten()
    flat = flat.to_numpy()
    mine = np.concatenate([s.positions.reshape(-1) for s in mcap_scenes if s.split == "test"][:128])
    assert np.array_equal(flat, mine)
    assert all(s.y is None for s in mcap_scenes if s.split == "test")


def test_synthetic_root_converts(synth: Path, synth_map: HDMap, tmp_path: Path) -> None:
    out = tmp_path / "o"
    manifest = _convert(synth, synth / "map_files", out, hdmap=synth_map, shard_size=8, mcap_viz=False)
    assert {k: v["num_scenes"] for k, v in manifest["splits"].items()} == {"train": 28, "val": 8, "test": 4}
    assert "verify: 12 files OK" in inspect_shards(out, verify=True)
    for a, b in zip(_all_scenes(out, manifest, "parquet"), _all_scenes(out, manifest, "mcap")):
        assert_same_scene(a, b)
    # a rerun verifies and keeps every shard; changed options are refused; --overwrite starts over
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*.parquet")}
    again = _convert(synth, synth / "map_files", out, hdmap=synth_map, shard_size=8, mcap_viz=False)
    assert _shard_view(again) == _shard_view(manifest)
    assert before == {p: p.stat().st_mtime_ns for p in out.rglob("*.parquet")}
    with pytest.raises(AdmbenchError, match="different options.*shard_size"):
        _convert(synth, synth / "map_files", out, hdmap=synth_map, shard_size=16, mcap_viz=False)
    fresh = _convert(synth, synth / "map_files", out, hdmap=synth_map, shard_size=16, mcap_viz=False,
                     formats=["parquet"], overwrite=True)
    assert len(fresh["splits"]["train"]["shards"]) == 2 and not list(out.rglob("*.mcap"))


def test_partitions_and_merge_equal_a_single_run(synth: Path, synth_map: HDMap, tmp_path: Path) -> None:
    kw = dict(hdmap=synth_map, shard_size=5, mcap_viz=False)
    single = _convert(synth, synth / "map_files", tmp_path / "single", **kw)
    shared = tmp_path / "shared"  # all partitions into one directory
    for i in range(3):
        part = _convert(synth, synth / "map_files", shared, partition=(i, 3), **kw)
        assert (shared / f"manifest.part-{i}-of-3.json").is_file() and part["partition"]["index"] == i
    assert not (shared / "manifest.json").exists()
    with pytest.raises(AdmbenchError, match="need each of 0..2"):
        merge([shared / "manifest.part-0-of-3.json", shared / "manifest.part-2-of-3.json"], shared)
    merged = merge([shared], shared)
    assert _shard_view(merged) == _shard_view(single)
    assert "verify: 18 files OK" in inspect_shards(shared, verify=True)
    # partitions on different "machines", merged into a third directory
    dirs = [tmp_path / f"m{i}" for i in range(2)]
    for i, d in enumerate(dirs):
        _convert(synth, synth / "map_files", d, partition=(i, 2), **kw)
    elsewhere = merge(dirs, tmp_path / "merged")
    assert _shard_view(elsewhere) == _shard_view(single)
    assert "verify: 18 files OK" in inspect_shards(tmp_path / "merged", verify=True)
    with pytest.raises(AdmbenchError, match="different options"):
        _convert(synth, synth / "map_files", tmp_path / "m9", partition=(1, 2), hdmap=synth_map, shard_size=4)
        merge([dirs[0], tmp_path / "m9"], tmp_path / "bad")


def _bad_mix(synth: Path, dst: Path) -> list[str]:
    """A val folder: the synthetic val CSVs plus three bad ones; returns the bad names."""
    data = dst / "val" / "data"
    shutil.copytree(synth / "val" / "data", data)
    good = sorted(data.glob("*.csv"))
    lines = good[0].read_text().splitlines()
    (data / "1000001.csv").write_text("this is not,a csv\n1,2\n")
    (data / "1000002.csv").write_text(lines[0] + "\n")  # header only
    stamps = sorted({ln.split(",")[0] for ln in lines[1:]}, key=float)[:10]
    (data / "1000003.csv").write_text("\n".join([lines[0]] + [ln for ln in lines[1:] if ln.split(",")[0] in stamps]))
    return ["1000001.csv", "1000002.csv", "1000003.csv"]


def test_bad_csvs_fail_or_skip(synth: Path, synth_map: HDMap, tmp_path: Path) -> None:
    bad = _bad_mix(synth, tmp_path / "root")
    out = tmp_path / "fail"
    with pytest.raises(AdmbenchError, match=r"scene 1000001 \(.*1000001.csv\) rejected"):
        _convert(tmp_path / "root", synth / "map_files", out, hdmap=synth_map, shard_size=4)
    # the shard holding the bad scene was never written, and nothing temporary is left
    assert not (out / "val" / "val-00002.parquet").exists() and not list(out.rglob(".*tmp-*"))
    assert not (out / "manifest.json").exists()
    skip = _convert(tmp_path / "root", synth / "map_files", tmp_path / "skip", hdmap=synth_map, shard_size=4,
                    on_error="skip")
    val = skip["splits"]["val"]
    assert (val["num_scenes"], val["num_errors"]) == (8, 3)
    errors = [json.loads(x) for x in (tmp_path / "skip" / val["errors"]).read_text().splitlines()]
    assert [Path(e["file"]).name for e in errors] == bad and all(e["reason"] for e in errors)
    assert [e["seq_id"] for e in errors] == [1000001, 1000002, 1000003]
    assert not any(i > 10**6 for sh in val["shards"] for i in sh["seq_ids"])
    # the failed run resumes under --on-error skip (finished shards kept) and then matches
    resumed = _convert(tmp_path / "root", synth / "map_files", out, hdmap=synth_map, shard_size=4, on_error="skip")
    assert _shard_view(resumed) == _shard_view(skip)


def test_truncated_archive_is_named(synth: Path, synth_map: HDMap, tmp_path: Path) -> None:
    archive = tmp_path / "forecasting_train_v1.1.tar.gz"
    with tarfile.open(archive, "w:gz") as tar:
        tar.add(synth / "train", arcname="train")
    cut = tmp_path / "cut" / archive.name
    cut.parent.mkdir()
    cut.write_bytes(archive.read_bytes()[: archive.stat().st_size * 2 // 3])
    ok = _convert(archive, synth / "map_files", tmp_path / "ok", hdmap=synth_map, formats=["parquet"])
    assert ok["splits"]["train"]["num_scenes"] == 28
    # a rerun takes the archive listing saved by the first run (no second listing pass)
    listing = json.loads((tmp_path / "ok" / ".convert" / "listing-train.json").read_text())
    assert len(listing["seq_ids"]) == 28 and listing["key"]["bytes"] == archive.stat().st_size
    from admbench.datasets.argoverse1 import sources

    original = sources.ArchiveSource.seq_ids
    sources.ArchiveSource.seq_ids = lambda self, **kw: pytest.fail("archive listed again")
    try:
        again = _convert(archive, synth / "map_files", tmp_path / "ok", hdmap=synth_map, formats=["parquet"])
    finally:
        sources.ArchiveSource.seq_ids = original
    assert _shard_view(again) == _shard_view(ok)
    with pytest.raises(AdmbenchError, match="forecasting_train_v1.1.tar.gz"):
        _convert(cut, synth / "map_files", tmp_path / "o", hdmap=synth_map, formats=["parquet"])
    assert not (tmp_path / "o" / "manifest.json").exists()


def test_verify_names_a_corrupt_shard(synth: Path, synth_map: HDMap, tmp_path: Path) -> None:
    out = tmp_path / "o"
    manifest = _convert(synth, synth / "map_files", out, hdmap=synth_map, shard_size=16, mcap_viz=False,
                        splits=["val", "test_obs"])
    victim = out / manifest["splits"]["val"]["shards"][0]["files"]["mcap"]["name"]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    inspect_shards(out, verify=False)  # the summary does not read shard bodies
    with pytest.raises(AdmbenchError, match=r"1 of 4 shard files failed.*val-00000.mcap: sha256"):
        inspect_shards(out, verify=True)
    # a resumed run notices the corrupt shard and redoes exactly that one
    again = _convert(synth, synth / "map_files", out, hdmap=synth_map, shard_size=16, mcap_viz=False,
                     splits=["val", "test_obs"])
    assert _shard_view(again) == _shard_view(manifest)
    assert "verify: 4 files OK" in inspect_shards(out, verify=True)


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "admbench", "convert", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO, **kw)


def test_kill_9_and_resume_equals_uninterrupted(synth: Path, synth_map: HDMap, tmp_path: Path) -> None:
    common = ["--root", str(synth), "--maps", str(synth / "map_files"), "--shard-size", "1", "--no-mcap-viz",
              "--workers", "2"]
    reference = _convert(synth, synth / "map_files", tmp_path / "ref", hdmap=synth_map, shard_size=1,
                         mcap_viz=False)
    out = tmp_path / "killed"
    proc = _cli(*common, "--out", str(out), start_new_session=True)
    deadline = time.time() + 60
    while time.time() < deadline and len(list((out / ".convert").glob("*-*.json"))) < 3 and proc.poll() is None:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)  # the parent and its workers, mid-run
    proc.wait()
    done_before = {p.name: p.stat().st_mtime_ns for p in (out / ".convert").glob("*-*.json")}
    assert done_before and not (out / "manifest.json").exists()
    proc = _cli(*common, "--out", str(out))
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "train: 28 scenes in 28 shard(s)" in stdout
    resumed = json.loads((out / "manifest.json").read_text())
    assert _shard_view(resumed) == _shard_view(reference)
    ids = [i for s in resumed["splits"].values() for sh in s["shards"] for i in sh["seq_ids"]]
    assert len(ids) == len(set(ids)) == 40
    # shards finished before the kill were verified, not redone
    after = {p.name: p.stat().st_mtime_ns for p in (out / ".convert").glob("*-*.json")}
    assert all(after[name] == t for name, t in done_before.items())
    assert not list(out.rglob(".*tmp-*"))


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    proc = _cli("--root", str(tmp_path / "nope"), "--maps", str(tmp_path), "--out", str(tmp_path / "o"))
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 2 and stderr.count("\n") == 1 and "nope" in stderr


def test_cli_several_roots_partitions_and_merge(synth: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    common = ["--root", str(synth / "val"), str(synth / "test_obs"), "--maps", str(synth / "map_files"),
              "--out", str(out), "--shard-size", "3", "--format", "parquet", "--num-partitions", "2"]
    for i in range(2):
        proc = _cli(*common, "--partition", str(i))
        stdout, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 0, stderr
        assert f"manifest.part-{i}-of-2.json" in stdout
    proc = _cli("merge", str(out), "--out", str(out))
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert "val: 8 scenes in 3 shard(s); test: 4 scenes in 2 shard(s)" in stdout
    assert "verify: 5 files OK" in inspect_shards(out, verify=True)


def test_unsorted_archive_with_a_small_buffer_takes_several_passes(synth: Path, synth_map: HDMap,
                                                                   tmp_path: Path) -> None:
    archive = tmp_path / "forecasting_val_v1.1.tar.gz"
    csvs = sorted((synth / "val" / "data").glob("*.csv"), key=lambda p: int(p.stem))
    with tarfile.open(archive, "w:gz") as tar:  # every shard's two files far apart: 0 2 4 6 1 3 5 7
        for csv in csvs[0::2] + csvs[1::2]:
            tar.add(csv, arcname=f"val/data/{csv.name}")
    from admbench.datasets.argoverse1 import sources

    passes = []
    original = sources.ArchiveSource.iter_files

    def counting(self, wanted=None):
        passes.append(len(wanted or ()))
        return original(self, wanted)

    sources.ArchiveSource.iter_files = counting
    try:
        small = _convert(archive, synth / "map_files", tmp_path / "small", hdmap=synth_map, shard_size=2,
                         formats=["parquet"], buffer_bytes=1)
    finally:
        sources.ArchiveSource.iter_files = original
    single = _convert(synth / "val", synth / "map_files", tmp_path / "single", hdmap=synth_map, shard_size=2,
                      formats=["parquet"])
    assert len(passes) == 4 and passes == [8, 6, 4, 2]  # one shard per pass with a 1-byte buffer
    assert [sh["seq_ids"] for sh in small["splits"]["val"]["shards"]] == \
        [sh["seq_ids"] for sh in single["splits"]["val"]["shards"]]


def test_archives_streamed_by_two_workers_write_the_shards_of_one_process(synth: Path, tmp_path: Path) -> None:
    """The official archives, listed and then streamed again by a two-worker run, give the same files
    byte for byte as a one-process run over the same archives."""
    archives = []
    for folder in ("train", "val", "test_obs"):
        archive = tmp_path / f"forecasting_{folder}_v1.1.tar.gz"
        with tarfile.open(archive, "w:gz") as tar:
            tar.add(synth / folder, arcname=folder)
        archives.append(archive)
    maps = synth / "map_files"
    streamed = _convert(archives, maps, tmp_path / "streamed", workers=2, shard_size=8, formats=("parquet", "mcap"))
    one = _convert(archives, maps, tmp_path / "one", workers=1, shard_size=8, formats=("parquet", "mcap"))
    assert _shard_view(streamed) == _shard_view(one)
    files = sorted(p.relative_to(tmp_path / "streamed") for p in (tmp_path / "streamed").glob("*/*")
                   if p.suffix in (".parquet", ".mcap"))
    assert len(files) == 12
    for rel in files:
        assert (tmp_path / "streamed" / rel).read_bytes() == (tmp_path / "one" / rel).read_bytes(), rel


def test_runner_releases_the_largest_tasks_first() -> None:
    from admbench.convert.convert import ShardTask, _Runner

    runner = _Runner(1, None)
    submitted: list[tuple[str, int]] = []
    runner.submit = lambda task, real=runner.submit: submitted.append((task.split, task.index)) \
        if runner.deferred is None else real(task)
    runner.defer()
    for split, index, n in (("train", 0, 8), ("train", 1, 3), ("val", 0, 5), ("test", 0, 8)):
        runner.submit(ShardTask(split, index, list(range(n)), [object()] * n))
    assert submitted == []
    runner.release()
    assert submitted == [("train", 0), ("test", 0), ("val", 0), ("train", 1)]  # stable among equals


def test_pieces_per_shard() -> None:
    from admbench.convert.convert import pieces_per_shard

    assert pieces_per_shard(10, 1, 512) == 1  # no pool
    assert pieces_per_shard(4, 2, 512) == 1  # two shards per worker: whole shards
    assert pieces_per_shard(3, 2, 512) == 2
    assert pieces_per_shard(1, 8, 512) == 16
    assert pieces_per_shard(1, 8, 64) == 2  # no piece below MIN_PIECE scenes
    assert pieces_per_shard(1, 2, 16) == 1


def test_shards_cut_into_pieces_are_written_as_by_one_worker(synth: Path, tmp_path: Path) -> None:
    """Fewer shards than twice the workers: each shard is converted in pieces by several workers and
    written by one; the files are byte for byte those of a one-process run."""
    maps = synth / "map_files"
    one = _convert(synth, maps, tmp_path / "one", workers=1, formats=("parquet", "mcap"))
    two = _convert(synth, maps, tmp_path / "two", workers=2, formats=("parquet", "mcap"))
    assert {k: v["num_scenes"] for k, v in one["splits"].items()} == {k: v["num_scenes"] for k, v in two["splits"].items()}
    files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").glob("*/*") if p.suffix in (".parquet", ".mcap"))
    assert files
    for rel in files:
        assert (tmp_path / "one" / rel).read_bytes() == (tmp_path / "two" / rel).read_bytes(), rel
