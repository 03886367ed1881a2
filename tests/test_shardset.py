"""ShardSet: the one strict shard reader.

Each defect below has a test here that fails on the reader it replaced: flipped bytes in a
val shard were evaluated (exit 0), a killed conversion was trained on, a deleted val shard turned
validation off, ``../../../../etc/passwd`` in a manifest was opened, and train/eval accepted
manifests that ``inspect`` rejects.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from admbench.data.reader import SceneLoader
from admbench.models.random_scene import random_scene
from admbench.scene.contract import NUM_FUTURE, NUM_HISTORY
from admbench.shards import shardset as shardset_module
from admbench.shards.arrow_schema import SCHEMA_VERSION
from admbench.shards.errors import (
    ManifestError,
    ModelMismatch,
    SchemaMismatch,
    ShardCorrupt,
    ShardMissing,
    ShardSetError,
    UnfinishedConversion,
    UnknownSplit,
    UnsafeShardName,
)
from admbench.shards.shardset import ShardSet
from admbench.shards.write import write_shard_set
from tests.helpers.cli import main_in_process


def _scenes(split: str, n: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    out = [random_scene(rng, num_actors=4, num_lanes=6, seq_id=seed * 1000 + i, with_future=split != "test")
           for i in range(n)]
    for s in out:
        s.split = split
    return out


@pytest.fixture
def shard_dir(tmp_path: Path) -> Path:
    """train 6 scenes, val 4, test 3, in Parquet shards of 2 scenes."""
    root = tmp_path / "shards"
    write_shard_set(root, {"train": _scenes("train", 6, 1), "val": _scenes("val", 4, 2),
                           "test": _scenes("test", 3, 3)}, radius=50.0, shard_size=2)
    return root


def _main(capsys: pytest.CaptureFixture[str], *args: str) -> subprocess.CompletedProcess:
    """``admbench.cli.main`` in this process (no interpreter start-up), as a CompletedProcess."""
    return subprocess.CompletedProcess(args, *main_in_process(capsys, *args))


def _one_line_error(res: subprocess.CompletedProcess) -> str:
    """The CLI's contract for bad input: exit 2, one line on stderr, no traceback."""
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("admbench: error: "), res.stderr
    return lines[0]


def _edit_manifest(root: Path, edit) -> None:
    doc = json.loads((root / "manifest.json").read_text())
    edit(doc)
    (root / "manifest.json").write_text(json.dumps(doc))


def _flip(path: Path, count: int = 8) -> None:
    """Flip ``count`` bytes in the middle of the file (same size, other content)."""
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    for i in range(mid, mid + count):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # a change this process can see


def test_open_exposes_catalogue_and_build_options(shard_dir: Path) -> None:
    s = ShardSet.open(shard_dir)
    assert s.split_names == ("train", "val", "test")
    assert [s.num_scenes(n) for n in s.split_names] == [6, 4, 3]
    assert s.seq_ids("val") == [2000, 2001, 2002, 2003]
    assert s.seq_ids("test_obs") == s.seq_ids("test") == [3000, 3001, 3002]
    assert [p.name for p in s.paths("val")] == ["val-00000.parquet", "val-00001.parquet"]
    assert all(p.is_file() and p.parent.parent == shard_dir for p in s.paths("val"))
    assert [sh.num_scenes for sh in s.split("val").shards] == [2, 2]
    o = s.options
    assert (o.radius, o.num_history, o.num_future) == (50.0, NUM_HISTORY, NUM_FUTURE)
    assert (o.dataset, o.schema_version, o.formats, o.mcap_viz) == ("argoverse1", SCHEMA_VERSION, ("parquet",), False)
    assert o.get("row_group_size") == 1024 and o.get("not an option") is None
    assert not s.has_split("sample")
    with pytest.raises(UnknownSplit, match=r"manifest.json: no split 'sample' in the manifest \(splits: train, val, test\)"):
        s.split("forecasting_sample")
    # a field added by a later converter (e.g. another dataset) is exposed without a code change
    _edit_manifest(shard_dir, lambda d: d.update(dataset="argoverse2") or d["options"].update(num_future=60, extra=1))
    o = ShardSet.open(shard_dir).options
    assert (o.dataset, o.num_future, o.get("extra")) == ("argoverse2", 60, 1)


def test_scenes_round_trip_through_the_verified_path(shard_dir: Path) -> None:
    s = ShardSet.open(shard_dir)
    ids = [sc.seq_id for sc in s.iter_scenes("val")]
    assert ids == s.seq_ids("val")
    assert [sc.seq_id for sc in s.load_scenes("val", [2003, 2000])] == [2000, 2003]
    batches = list(SceneLoader(shard_dir, "val", batch_size=3))
    assert [b.seq_id.tolist() for b in batches] == [[2000, 2001, 2002], [2003]]


def test_flipped_bytes_in_a_val_shard_eval_refuses(shard_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    victim = shard_dir / "val" / "val-00001.parquet"
    _flip(victim)
    line = _one_line_error(_main(capsys, "eval", "--checkpoint", "cv", "--shards", str(shard_dir), "--split", "val",
                                 "--device", "cpu"))
    assert line == f"admbench: error: {victim}: sha256 differs from the manifest (corrupt or modified)"
    # every reader: the batch loader, scene iteration, one scene by id
    with pytest.raises(ShardCorrupt, match="val-00001.parquet: sha256 differs"):
        list(SceneLoader(shard_dir, "val", batch_size=2, cache=False))
    with pytest.raises(ShardCorrupt, match="val-00001.parquet: sha256 differs"):
        list(ShardSet.open(shard_dir).iter_scenes("val"))
    with pytest.raises(ShardCorrupt, match="val-00001.parquet"):
        ShardSet.open(shard_dir).load_scenes("val", [2003])
    # the other shard is intact and still readable alone
    assert [sc.seq_id for sc in ShardSet.open(shard_dir).load_scenes("val", [2000])] == [2000]


def test_killed_conversion_is_refused_with_the_resume_command(shard_dir: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    # what a kill before the last step leaves: the run record, finished shards, no manifest.json
    (shard_dir / ".convert").mkdir()
    (shard_dir / ".convert" / "run.json").write_text(json.dumps(
        {"options": {"radius": 50.0}, "inputs": {"roots": ["/data/av1/train"], "maps": "/data/av1/map_files"}}))
    (shard_dir / "manifest.json").unlink()
    resume = f"admbench convert --root /data/av1/train --maps /data/av1/map_files --out {shard_dir}"
    with pytest.raises(UnfinishedConversion, match="the conversion into this folder did not finish") as err:
        SceneLoader(shard_dir, "train", batch_size=2)
    assert resume in str(err.value)
    line = _one_line_error(_main(capsys, "train", "--model", "hivt", "--shards", str(shard_dir), "--out",
                                str(tmp_path / "run"), "--max-steps", "1", "--device", "cpu"))
    assert "did not finish" in line and resume in line
    assert not (tmp_path / "run" / "stage1.pt").exists()
    # partitions converted but never merged: the merge command is named
    (shard_dir / "manifest.part-0-of-2.json").write_text("{}")
    with pytest.raises(UnfinishedConversion, match="admbench convert merge"):
        ShardSet.open(shard_dir)
    # a folder that never saw a conversion is simply not shards
    (tmp_path / "empty").mkdir()
    with pytest.raises(ShardSetError, match="not an admbench shard directory"):
        ShardSet.open(tmp_path / "empty")


def test_deleted_val_shard_train_refuses(shard_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    victim = shard_dir / "val" / "val-00001.parquet"
    victim.unlink()
    line = _one_line_error(_main(capsys, "train", "--model", "hivt", "--shards", str(shard_dir), "--out",
                                str(tmp_path / "run"), "--max-steps", "1", "--device", "cpu"))
    assert line == f"admbench: error: {victim}: listed in {shard_dir / 'manifest.json'} but missing"
    assert not (tmp_path / "run" / "stage1.pt").exists()
    from admbench.training import loop

    with pytest.raises(ShardMissing, match="val-00001.parquet"):
        loop._has_split(shard_dir, "val")


def test_truncated_shard_is_refused_at_open(shard_dir: Path) -> None:
    victim = shard_dir / "train" / "train-00000.parquet"
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])
    with pytest.raises(ShardCorrupt, match=rf"train-00000.parquet: {len(data) // 2} bytes, the manifest says "
                                           rf"{len(data)} \(truncated or modified\)"):
        ShardSet.open(shard_dir)


@pytest.mark.parametrize("name", ["../../../../etc/passwd", "/etc/passwd", "val/../../outside.parquet",
                                  "val\\..\\..\\x.parquet", "val/val-00000.mcap"])
def test_shard_names_outside_the_folder_are_refused(shard_dir: Path, name: str) -> None:
    def edit(doc):
        doc["splits"]["val"]["shards"][0]["files"]["parquet"]["name"] = name

    _edit_manifest(shard_dir, edit)
    with pytest.raises(UnsafeShardName, match="manifest.json: shard name"):
        SceneLoader(shard_dir, "val", batch_size=2)
    with pytest.raises(UnsafeShardName):
        ShardSet.open(shard_dir)


def test_a_symlink_out_of_the_folder_is_refused(shard_dir: Path, tmp_path: Path) -> None:
    victim = shard_dir / "val" / "val-00000.parquet"
    outside = tmp_path / "elsewhere.parquet"
    victim.rename(outside)
    victim.symlink_to(outside)
    with pytest.raises(UnsafeShardName, match=r"'val/val-00000.parquet' resolves outside the shard folder"):
        ShardSet.open(shard_dir)
    # a symlink that stays inside the folder is a plain file of the folder
    victim.unlink()
    (shard_dir / "store").mkdir()
    outside.rename(shard_dir / "store" / "v0.parquet")
    victim.symlink_to(shard_dir / "store" / "v0.parquet")
    assert ShardSet.open(shard_dir).seq_ids("val")[:2] == [2000, 2001]


def _no_options(d):
    del d["options"]


def _bad_sha(d):
    d["splits"]["train"]["shards"][0]["files"]["parquet"]["sha256"] = "00"


def _bad_count(d):
    d["splits"]["train"]["num_scenes"] = 7


def _ids_mismatch(d):
    d["splits"]["train"]["shards"][0]["seq_ids"].pop()


def _twice(d):
    d["splits"]["val"]["shards"][1]["seq_ids"] = d["splits"]["val"]["shards"][0]["seq_ids"]


def _partition(d):
    d["partition"] = {"index": 0, "count": 2}


def _bytes_text(d):
    d["splits"]["train"]["shards"][0]["files"]["parquet"]["bytes"] = "many"


def _no_radius(d):
    del d["options"]["radius"]


def _splits_list(d):
    d["splits"] = []


BROKEN = {"no options": (_no_options, "no 'options'"), "sha256": (_bad_sha, "sha256 is not 64 hex digits"),
          "count": (_bad_count, "num_scenes is 7, its shards list 6"),
          "ids": (_ids_mismatch, "lists 1 seq ids for 2 scenes"), "twice": (_twice, "a seq id more than once"),
          "partition": (_partition, "one partition's manifest"), "bytes": (_bytes_text, "bytes must be"),
          "radius": (_no_radius, "options.radius"), "splits": (_splits_list, "splits is not an object")}


@pytest.mark.parametrize("case", list(BROKEN))
def test_train_and_eval_accept_only_manifests_inspect_accepts(shard_dir: Path, case: str) -> None:
    edit, message = BROKEN[case]
    _edit_manifest(shard_dir, edit)
    with pytest.raises((ManifestError, UnfinishedConversion), match=message):
        ShardSet.open(shard_dir)
    with pytest.raises((ManifestError, UnfinishedConversion), match=message):
        SceneLoader(shard_dir, "train", batch_size=2)
    from admbench.evaluation.evaluate import EvalOptions, evaluate_checkpoint

    with pytest.raises((ManifestError, UnfinishedConversion), match=message):
        evaluate_checkpoint("cv", shard_dir, "val", EvalOptions(device="cpu"))
    from admbench.shards.inspect import inspect_shards

    with pytest.raises((ManifestError, UnfinishedConversion), match=message):
        inspect_shards(shard_dir)


def test_not_json_manifest(shard_dir: Path) -> None:
    (shard_dir / "manifest.json").write_bytes(b"\x00\xff not json")
    with pytest.raises(ManifestError, match="manifest.json: not a readable JSON file"):
        ShardSet.open(shard_dir)


def test_other_schema_version_is_refused_on_read(shard_dir: Path) -> None:
    _edit_manifest(shard_dir, lambda d: d.update(schema_version=SCHEMA_VERSION - 1))
    s = ShardSet.open(shard_dir)  # the catalogue is readable (inspect shows it) ...
    assert s.num_scenes("train") == 6
    with pytest.raises(SchemaMismatch, match="convert the data again"):  # ... the scenes are not
        list(s.iter_scenes("train"))
    with pytest.raises(SchemaMismatch):
        SceneLoader(shard_dir, "train", batch_size=2)


def test_each_shard_is_hashed_once_per_process_and_again_after_a_change(shard_dir: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import hashlib

    calls, real = [], hashlib.sha256

    def counting(data):
        calls.append(len(data))
        return real(data)

    monkeypatch.setattr(shardset_module, "_VERIFIED", {})
    monkeypatch.setattr(shardset_module.hashlib, "sha256", counting)
    loader = SceneLoader(shard_dir, "val", batch_size=2, cache=False)
    for epoch in range(3):
        loader.set_epoch(epoch)
        assert sum(b.num_scenes for b in loader) == 4
    assert len(calls) == 2  # two shards, three epochs: hashed on the first read only
    _flip(shard_dir / "val" / "val-00000.parquet")
    with pytest.raises(ShardCorrupt, match="val-00000.parquet: sha256 differs"):
        list(loader)
    assert len(calls) == 3


def test_check_model_refuses_another_radius_or_horizon(shard_dir: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    s = ShardSet.open(shard_dir)
    s.check_model({"radius": 50, "hidden": 8})
    s.check_model({})  # constant velocity: nothing to compare
    with pytest.raises(ModelMismatch, match=r"ck.pt: model was configured with radius 30.0 \(shards: 50.0\)"):
        s.check_model({"radius": 30.0}, where="ck.pt")
    with pytest.raises(ModelMismatch, match=r"num_future 60 \(shards: 30\)"):
        s.check_model({"radius": 50.0, "num_future": 60})
    # where a model meets shards: eval refuses a checkpoint built for another radius
    from admbench.models.checkpoint import build_model_from_dict, model_config_dict, save_checkpoint

    model = build_model_from_dict("hivt", {"hidden": 8, "num_heads": 2, "radius": 30.0})
    with pytest.raises(ModelMismatch, match="'hivt' was configured with radius 30.0"):
        s.check_model(model)
    ck = tmp_path / "hivt-r30.pt"
    save_checkpoint(ck, {"model_name": "hivt", "model_config": model_config_dict(model),
                         "model_state": model.state_dict(), "stage": 1})
    line = _one_line_error(_main(capsys, "eval", "--checkpoint", str(ck), "--shards", str(shard_dir), "--device", "cpu"))
    assert f"{ck}: model 'hivt' was configured with radius 30.0 (shards: 50.0)" in line


# ---- every shard a command reads is verified before its first step ------------------------------


def test_a_corrupt_val_shard_stops_train_before_the_first_step(shard_dir: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    from admbench.training import loop

    steps: list[int] = []
    real = loop._Run._step
    monkeypatch.setattr(loop._Run, "_step", lambda self, batch: steps.append(1) or real(self, batch))
    victim = shard_dir / "val" / "val-00001.parquet"
    _flip(victim)
    line = _one_line_error(_main(capsys, "train", "--model", "hivt", "--shards", str(shard_dir), "--out",
                                str(tmp_path / "run"), "--max-steps", "1", "--device", "cpu"))
    assert line == f"admbench: error: {victim}: sha256 differs from the manifest (corrupt or modified)"
    assert steps == [] and not (tmp_path / "run" / "stage1.pt").exists()


def test_verify_files_hashes_each_file_once(shard_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import hashlib

    calls, real = [], hashlib.sha256
    monkeypatch.setattr(shardset_module, "_VERIFIED", {})
    monkeypatch.setattr(shardset_module.hashlib, "sha256", lambda data: calls.append(1) or real(data))
    s = ShardSet.open(shard_dir)
    assert s.verify_files(["train", "val"]) == 5 and len(calls) == 5
    assert s.verify_files(["train", "val"]) == 0  # already verified and unchanged: one stat each
    assert len(list(s.iter_scenes("val"))) == 4 and len(calls) == 5  # and the reads that follow hash nothing
    assert s.verify_files(["test"], max_scenes=1) == 1  # only the shards that hold the first scenes
    _flip(shard_dir / "train" / "train-00002.parquet")
    with pytest.raises(ShardCorrupt, match="train-00002.parquet: sha256 differs"):
        s.verify_files(["train"])


# ---- manifest seq ids are held to the shards' contents --------------------------------------------


def _edit_first_val_id(shard_dir: Path, new: int = 999999) -> None:
    _edit_manifest(shard_dir, lambda d: d["splits"]["val"]["shards"][0]["seq_ids"].__setitem__(0, new))


def test_an_edited_manifest_seq_id_is_refused_by_every_reader(shard_dir: Path) -> None:
    _edit_first_val_id(shard_dir)
    victim = shard_dir / "val" / "val-00000.parquet"
    s = ShardSet.open(shard_dir)
    with pytest.raises(ShardCorrupt, match=rf"{victim}: scene #0 is seq id 2000, manifest.json lists 999999"):
        list(s.iter_scenes("val"))
    with pytest.raises(ShardCorrupt, match=rf"{victim}: does not hold seq id 999999, which manifest.json lists"):
        s.load_scenes("val", [999999])
    assert [sc.seq_id for sc in s.load_scenes("val", [2001])] == [2001]  # the ids that are there still read


def test_eval_and_render_refuse_an_edited_seq_id_in_one_line(shard_dir: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    _edit_first_val_id(shard_dir)
    victim = shard_dir / "val" / "val-00000.parquet"
    line = _one_line_error(_main(capsys, "eval", "--checkpoint", "cv", "--shards", str(shard_dir), "--split", "val",
                                "--device", "cpu"))
    assert line.startswith(f"admbench: error: {victim}: scene #0 is seq id 2000")
    line = _one_line_error(_main(capsys, "render", "--checkpoint", "cv", "--shards", str(shard_dir), "--split", "val",
                                "--scene", "999999", "--out", str(tmp_path / "s.png"), "--device", "cpu"))
    assert line.startswith(f"admbench: error: {victim}: does not hold seq id 999999")
    assert not (tmp_path / "s.png").exists()


def test_submit_refuses_an_edited_seq_id(shard_dir: Path) -> None:
    from admbench.submission.predict import checkpoint_predictions

    _edit_first_val_id(shard_dir, 2003)  # a duplicate of a real id elsewhere: refused at open already
    with pytest.raises(ManifestError, match="lists a seq id more than once"):
        ShardSet.open(shard_dir)
    _edit_first_val_id(shard_dir, 424242)
    with pytest.raises(ShardCorrupt, match="scene #0 is seq id 2000, manifest.json lists 424242"):
        checkpoint_predictions("cv", shard_dir, "val")


# ---- convert merge confines every name a partial manifest holds ----------------------------------


@pytest.mark.parametrize("field", ["shard", "errors"])
def test_merge_refuses_a_part_manifest_naming_a_path_outside(shard_dir: Path, tmp_path: Path, field: str,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    doc = json.loads((shard_dir / "manifest.json").read_text())
    doc["partition"] = {"index": 0, "count": 1}
    if field == "shard":
        doc["splits"]["val"]["shards"][0]["files"]["parquet"]["name"] = "../../../../etc/passwd"
    else:
        doc["splits"]["val"]["errors"] = "../../../../etc/passwd"
    part = shard_dir / "manifest.part-0-of-1.json"
    part.write_text(json.dumps(doc))
    (shard_dir / "manifest.json").unlink()
    out = tmp_path / "merged"
    line = _one_line_error(_main(capsys, "convert", "merge", str(shard_dir), "--out", str(out)))
    assert line == f"admbench: error: {part}: shard name '../../../../etc/passwd' points outside the shard folder"
    assert not (out / "manifest.json").exists()


def test_eval_and_submit_read_the_manifest_once_and_leave_the_options_as_given(
        shard_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """One open of the shard folder serves the model's lengths, the fit check and the scenes; the
    caller's options are copied, not changed (the device resolved, the focal track chosen)."""
    from admbench.evaluation.evaluate import EvalOptions, evaluate_checkpoint
    from admbench.shards import shardset
    from admbench.submission.predict import checkpoint_predictions

    reads: list[Path] = []
    real = shardset._read_manifest
    monkeypatch.setattr(shardset, "_read_manifest", lambda root: reads.append(root) or real(root))
    opts = EvalOptions(device="auto", agents="all")
    result = evaluate_checkpoint("cv", shard_dir, "val", opts)
    assert reads == [shard_dir] and result.summary["num_scenes"] == 4
    assert (opts.device, opts.agents) == ("auto", "all")
    from admbench.core.device import resolve_device

    assert result.summary["options"]["device"] == resolve_device("auto")
    reads.clear()
    pred = checkpoint_predictions("cv", shard_dir, "test", opts)
    assert reads == [shard_dir] and int(pred.is_focal.sum()) == pred.num_actors == 3
    assert (opts.device, opts.agents) == ("auto", "all")


def test_a_table_reads_the_manifest_once(shard_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """make_table opens the shard folder once and every row (each model's fit check, the scenes, the
    dataset note) reads that one ShardSet; the written table names the folder, not the object."""
    from admbench.inference.options import PredictOptions
    from admbench.reports import make_table
    from admbench.shards import shardset

    reads: list[Path] = []
    real = shardset._read_manifest
    monkeypatch.setattr(shardset, "_read_manifest", lambda root: reads.append(root) or real(root))
    table, paths = make_table("accuracy", out=tmp_path / "t", checkpoints=[("CV again", "cv")], shards=shard_dir,
                              split="val", opts=PredictOptions(device="cpu"))
    assert reads == [shard_dir]
    assert [r["method"] for r in table.rows] == ["CV again", "constant velocity"]
    text = next(Path(p) for p in paths.values() if str(p).endswith(".md")).read_text()
    assert "ShardSet(" not in text and "val split of `" in text
