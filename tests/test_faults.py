"""Operating-system faults in every writer: one line naming the path and the error, exit 2, nothing
half-written.

The faults are injected by the one atomic-write module (:func:`admbench.core.atomic.inject_write_faults`),
so every command that writes through it meets the same full disk (ENOSPC), read-only file system
(EROFS), refused permission (EACCES) and path under a file (ENOTDIR); ``--out`` under a regular file
is also tried for real."""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from admbench.core.atomic import FAULT_ENV, inject_write_faults, write_text_atomic
from admbench.errors import AdmbenchError
from tests.helpers.tiny import Tiny, cli, one_error_line

FAULTS = ("ENOSPC", "EROFS", "EACCES", "ENOTDIR")


@pytest.fixture(scope="module")
def tiny(tiny_site: Tiny) -> Tiny:
    """The conftest's tiny site (read only here: every output goes to the test's own folder)."""
    return tiny_site


# writer -> arguments given the site and the output
WRITERS = {
    "convert": lambda t, o: ["convert", "--root", t.root, "--maps", t.maps, "--out", o, "--format", "parquet,mcap"],
    "synth": lambda t, o: ["synth", "--out", o, "--scenes", 3],
    "synth av2": lambda t, o: ["synth", "--format", "av2", "--out", o, "--scenes", 3],
    "train": lambda t, o: ["train", "--shards", t.shards, "--out", o, "--model", "hivt", "--config", t.small_toml,
                           "--max-steps", 1, "--num-threads", 1],
    "eval": lambda t, o: ["eval", "--checkpoint", "cv", "--shards", t.shards, "--out", o],
    "table": lambda t, o: ["table", "accuracy", "--shards", t.shards, "--out", o, "--max-scenes", 2],
    "submit": lambda t, o: ["submit", "--checkpoint", "cv", "--shards", t.shards, "--out", o / "test.h5"],
    "render": lambda t, o: ["render", "--checkpoint", "cv", "--shards", t.shards, "--scene", t.val_seq_id(),
                            "--out", o / "scene.png"],
    "render mcap": lambda t, o: ["render", "--checkpoint", "cv", "--shards", t.shards, "--scene", t.val_seq_id(),
                                 "--out", o / "scene.mcap"],
}


def _left(base: Path) -> list[str]:
    """Every file and folder under ``base`` (what a failed command left)."""
    return sorted(str(p.relative_to(base)) for p in base.rglob("*"))


@pytest.mark.parametrize("fault", FAULTS)
@pytest.mark.parametrize("writer", list(WRITERS))
@pytest.mark.parametrize("stage", ["folder", "file"])
def test_an_os_fault_in_any_writer_is_one_line_and_leaves_nothing(tiny: Tiny, tmp_path: Path, writer: str,
                                                                  fault: str, stage: str) -> None:
    """``folder``: the output folder cannot be created; ``file``: it exists, its first file cannot be
    written."""
    out = tmp_path / "out"
    if stage == "file":
        out.mkdir()
    with inject_write_faults(fault):
        line = one_error_line(cli(*WRITERS[writer](tiny, out)))
    assert os.strerror(getattr(errno, fault)) in line and f"({fault})" in line, line
    assert str(out) + ("/" if stage == "file" else "") in line, line  # names the path it could not write
    # no output, no temporary, no lock left behind (the folder that was there stays, empty)
    assert _left(tmp_path) == (["out"] if stage == "file" else []), _left(tmp_path)


@pytest.mark.parametrize("writer", ["convert", "eval", "submit", "render", "synth", "train"])
def test_out_under_a_regular_file(tiny: Tiny, tmp_path: Path, writer: str) -> None:
    (tmp_path / "file").write_text("a file, not a folder\n")
    line = one_error_line(cli(*WRITERS[writer](tiny, tmp_path / "file" / "sub")))
    assert str(tmp_path / "file") in line, line
    assert _left(tmp_path) == ["file"]


@pytest.mark.parametrize("after", [1, 3, 5])
def test_a_conversion_that_failed_mid_run_resumes_to_the_same_files(tiny: Tiny, tmp_path: Path, after: int) -> None:
    """A full disk after a few writes: one line, whole files only, and the same command, run again
    with space, finishes with the files of an uninterrupted run."""
    def args(out: Path) -> list[object]:
        return ["convert", "--root", tiny.root, "--maps", tiny.maps, "--out", out, "--format", "parquet",
                "--shard-size", 4]

    with inject_write_faults("ENOSPC", after=after):
        one_error_line(cli(*args(tmp_path / "out")))
    assert not list(tmp_path.rglob("*.tmp-*")) and not (tmp_path / "out" / "manifest.json").exists()
    assert cli(*args(tmp_path / "out")).exit_code == 0
    fresh = tmp_path / "fresh"
    assert cli(*args(fresh)).exit_code == 0
    names = sorted(p.relative_to(fresh) for p in fresh.rglob("*.parquet"))
    assert names == sorted(p.relative_to(tmp_path / "out") for p in (tmp_path / "out").rglob("*.parquet"))
    for name in names:
        assert (fresh / name).read_bytes() == (tmp_path / "out" / name).read_bytes()


def test_the_fault_hook_counts_and_matches(tmp_path: Path) -> None:
    with inject_write_faults("ENOSPC", after=1, match="b.txt"):
        write_text_atomic(tmp_path / "a.txt", "a")  # not matched
        write_text_atomic(tmp_path / "b.txt", "b")  # the one allowed write
        with pytest.raises(AdmbenchError, match=r"b.txt: cannot write: No space left on device \(ENOSPC\)"):
            write_text_atomic(tmp_path / "b.txt", "bb")
    assert (tmp_path / "b.txt").read_text() == "b" and sorted(os.listdir(tmp_path)) == ["a.txt", "b.txt"]


def test_the_fault_environment_variable_reaches_a_child_process(tmp_path: Path) -> None:
    from tests.helpers.cli import run_admbench

    os.environ[FAULT_ENV] = "EROFS"
    try:
        res = run_admbench("synth", "--out", tmp_path / "root", "--scenes", 2)
    finally:
        del os.environ[FAULT_ENV]
    assert res.code == 2 and res.err.startswith("admbench: error: ") and "(EROFS)" in res.err, res
    assert len(res.err.strip().splitlines()) == 1 and _left(tmp_path) == []


def test_the_cli_turns_a_stray_os_error_into_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The safety net for an OSError that no writer caught: the path and the error, exit 2."""
    import admbench.commands.models as models

    def boom(*_a: object, **_k: object) -> None:
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(tmp_path / "x"))

    monkeypatch.setattr(models.models, "callback", boom)
    line = one_error_line(cli("models"))
    assert line == f"admbench: error: {tmp_path / 'x'}: Permission denied", line
