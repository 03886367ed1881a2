"""One lock per output: a second command writing the same folder or file is refused in one line
naming the holder's pid (exit 2), a lock left by a dead process is taken over, and two conversions
into one folder never mix."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from admbench.core.lock import LockHeld, hold_lock, lock_path, output_lock
from tests.helpers.tiny import Tiny, cli, one_error_line


@pytest.fixture(scope="module")
def tiny(tiny_site: Tiny) -> Tiny:
    """The conftest's tiny site (read only here: every output goes to the test's own folder)."""
    return tiny_site


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


# command -> (arguments given the site and the output, the output named by --out, which lock)
COMMANDS = {
    "convert": lambda t, o: ["convert", "--root", t.root, "--maps", t.maps, "--out", o, "--format", "parquet"],
    "convert merge": lambda t, o: ["convert", "merge", t.shards, "--out", o],
    "synth": lambda t, o: ["synth", "--out", o, "--scenes", 2],
    "eval": lambda t, o: ["eval", "--checkpoint", "cv", "--shards", t.shards, "--out", o],
    "table": lambda t, o: ["table", "accuracy", "--shards", t.shards, "--out", o, "--max-scenes", 2],
    "submit": lambda t, o: ["submit", "--checkpoint", "cv", "--shards", t.shards, "--out", o],
    "render": lambda t, o: ["render", "--checkpoint", "cv", "--shards", t.shards, "--scene", t.val_seq_id(),
                            "--out", o],
    "demo": lambda t, o: ["demo", "--quick", "--out", o],
    "reproduce": lambda t, o: ["reproduce", "--root", t.root, "--out", o, "--work", o.with_name("work")],
}
OUT_NAME = {"submit": "test.h5", "render": "scene.png"}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_each_writing_command_refuses_a_held_lock(tiny: Tiny, tmp_path: Path, command: str) -> None:
    out = tmp_path / OUT_NAME.get(command, "out")
    with output_lock(out, "admbench test-holder"):
        line = one_error_line(cli(*COMMANDS[command](tiny, out)))
    assert f"pid {os.getpid()}" in line and "admbench test-holder" in line and str(out) in line, line
    assert not out.exists()  # refused before writing anything
    assert not lock_path(out).exists()  # and the holder's lock is gone with it


def test_train_refuses_a_held_stage_lock(tiny: Tiny, tmp_path: Path) -> None:
    run = tmp_path / "run"
    with hold_lock(run / ".stage1.lock", "admbench train --stage 1", target=run):
        line = one_error_line(cli("train", "--shards", tiny.shards, "--out", run, "--model", "hivt", "--config",
                                  tiny.small_toml, "--max-steps", 1, "--num-threads", 1))
    assert f"pid {os.getpid()}" in line and "admbench train --stage 1" in line, line
    assert not (run / "stage1.pt").exists()


def test_a_lock_left_by_a_dead_process_is_taken_over(tiny: Tiny, tmp_path: Path) -> None:
    out = tmp_path / "shards"
    lock = lock_path(out)
    lock.write_text(f"{_dead_pid()}\nadmbench convert\n")  # what a kill -9 mid-run leaves
    res = cli("convert", "--root", tiny.root, "--maps", tiny.maps, "--out", out, "--format", "parquet")
    assert res.exit_code == 0, res.output
    assert (out / "manifest.json").is_file() and not lock.exists()


def test_a_live_lock_names_its_holder_and_a_released_one_is_free(tmp_path: Path) -> None:
    target = tmp_path / "x"
    with output_lock(target, "admbench first"):
        with pytest.raises(LockHeld, match=rf"admbench first \(pid {os.getpid()}\) is writing here"):
            with output_lock(target, "admbench second"):
                pass
    with output_lock(target, "admbench second") as lock:
        assert lock.read_text().splitlines() == [str(os.getpid()), "admbench second"]
    assert not lock.exists()


def test_a_lock_held_by_another_process_is_refused(tmp_path: Path) -> None:
    target = tmp_path / "x"
    code = ("import sys, time; from admbench.core.lock import output_lock\n"
            "with output_lock(sys.argv[1], 'admbench convert'):\n"
            "    print('held', flush=True); time.sleep(60)\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    holder = subprocess.Popen([sys.executable, "-c", code, str(target)], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LockHeld, match=rf"admbench convert \(pid {holder.pid}\)"):
            with output_lock(target, "admbench convert"):
                pass
    finally:
        holder.kill()
        holder.wait()
    with output_lock(target, "admbench convert"):  # the kernel dropped the dead holder's lock
        pass


def test_two_concurrent_conversions_into_one_folder(tiny: Tiny, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                                    ) -> None:
    """The first conversion is held inside its first shard write; a second one into the same folder
    is refused at once, and the folder then holds the first run's manifest and files only."""
    import admbench.convert.convert as conv
    import admbench.convert.write as shard_writer

    out = tmp_path / "shards"
    inside, release = threading.Event(), threading.Event()
    real_write = conv.write_shard

    def slow_write(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        inside.set()
        assert release.wait(60)
        return real_write(*args, **kwargs)

    monkeypatch.setattr(shard_writer, "write_shard", slow_write)
    results: list[object] = []
    first = threading.Thread(target=lambda: results.append(conv.convert(
        [tiny.root], tiny.maps, out, conv.ConvertOptions(formats=("parquet",), progress=False))))
    first.start()
    try:
        assert inside.wait(60)
        line = one_error_line(cli("convert", "--root", tiny.root, "--maps", tiny.maps, "--out", out,
                                  "--format", "parquet,mcap", "--shard-size", 2))
        assert f"admbench convert (pid {os.getpid()}) is writing here" in line, line
    finally:
        release.set()
        first.join(120)
    assert len(results) == 1
    monkeypatch.setattr(shard_writer, "write_shard", real_write)
    from admbench.shards.shardset import ShardSet

    shardset = ShardSet.open(out)  # verified: every file is the first run's, as its manifest says
    assert shardset.manifest["options"]["shard_size"] == conv.DEFAULT_SHARD_SIZE
    assert not list(out.rglob("*.mcap")) and not list(out.rglob("*.tmp-*"))


def test_partitions_run_side_by_side_and_exclude_a_whole_run(tmp_path: Path) -> None:
    out = tmp_path / "shards"
    with output_lock(out, "admbench convert", key="part-0-of-2"):
        with output_lock(out, "admbench convert", key="part-1-of-2"):
            pass
        with pytest.raises(LockHeld, match=rf"admbench convert \(pid {os.getpid()}\).*part-0-of-2"):
            with output_lock(out, "admbench convert", key="part-0-of-2"):
                pass
        with pytest.raises(LockHeld, match=rf"admbench convert \(pid {os.getpid()}\)"):
            with output_lock(out, "admbench convert"):  # the whole folder, e.g. --overwrite
                pass
    with output_lock(out, "admbench convert"):
        with pytest.raises(LockHeld, match=rf"admbench convert \(pid {os.getpid()}\)"):
            with output_lock(out, "admbench convert", key="part-1-of-2"):
                pass
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_two_spellings_of_one_output_share_its_lock(tmp_path: Path) -> None:
    (tmp_path / "real").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "real")
    with output_lock(tmp_path / "real" / "shards", "admbench convert"):
        with pytest.raises(LockHeld):
            with output_lock(tmp_path / "alias" / "shards", "admbench convert"):
                pass
        with pytest.raises(LockHeld):
            with output_lock(tmp_path / "real" / ".." / "real" / "shards", "admbench convert"):
                pass
