"""The one atomic-write helper: nothing half-written is ever left at a final path.

Every file the package writes for a reader (shards, manifests, sidecars, checkpoints, tables,
eval outputs, submissions, renders, logs) goes through :func:`write_atomic`: the content is
written to a sibling temporary name, flushed to disk (``fsync`` of the file), renamed over the
final name (``os.replace``, atomic on POSIX within one directory), and the directory is
``fsync``-ed so the rename itself survives a power cut. A crash at any point leaves either the old
file or the new one, never a mix, and no temporary once the call returns or raises.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path


def tmp_name(path: Path) -> Path:
    """A sibling temporary name, unique per process, that the final rename replaces."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def fsync_path(path: Path) -> None:
    """Flush a file's (or a directory's entries') data to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp)`` then fsync ``tmp``, rename it to ``path`` and fsync the directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    try:
        write(tmp)
        fsync_path(tmp)
        os.replace(tmp, path)
        fsync_path(path.parent)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_bytes_atomic(path: Path, data: bytes) -> Path:
    """``data`` at ``path``, atomically (see :func:`write_atomic`)."""
    return write_atomic(path, lambda tmp: tmp.write_bytes(data))


def write_text_atomic(path: Path, text: str) -> Path:
    """``text`` (UTF-8) at ``path``, atomically (see :func:`write_atomic`)."""
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def copy_atomic(src: Path, dst: Path) -> Path:
    """A copy of ``src`` at ``dst``, atomically (see :func:`write_atomic`)."""
    return write_atomic(dst, lambda tmp: shutil.copyfile(src, tmp))


def publish_tree(tmp: Path, out: Path, trash: Path | None = None) -> None:
    """Move a finished directory ``tmp`` to ``out``. An existing ``out`` is first moved aside to
    ``trash`` (default ``.<name>.old-<pid>`` beside it) and deleted once the new tree is in place, so
    ``out`` is always the old tree or the new one, never a mix."""
    if out.is_dir() and not any(out.iterdir()):
        out.rmdir()
    if out.exists():
        trash = trash or out.parent / f".{out.name}.old-{os.getpid()}"
        os.replace(out, trash)
        os.replace(tmp, out)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(tmp, out)
    fsync_path(out.parent)
