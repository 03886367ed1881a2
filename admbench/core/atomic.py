"""The one atomic-write helper: nothing half-written is ever left at a final path.

Every file the package writes for a reader (shards, manifests, sidecars, checkpoints, tables,
eval outputs, submissions, renders, logs) goes through :func:`write_atomic`: the content is
written to a sibling temporary name, flushed to disk (``fsync`` of the file), renamed over the
final name (``os.replace``, atomic on POSIX within one directory), and the directory is
``fsync``-ed so the rename itself survives a power cut. A crash at any point leaves either the old
file or the new one, never a mix, and no temporary once the call returns or raises.

A kill -9 (or an OOM kill) mid-write skips the cleanup, so the next write to the same path first
removes the ``.NAME.tmp-<pid>`` files of processes that no longer run (never a live writer's).

An operating-system error on the way (a full disk, a read-only or forbidden folder, an output
path under a file) becomes one :class:`~admbench.errors.AdmbenchError` naming the path and the
error (:func:`os_error`), with the temporary removed. The same errors can be injected on purpose
(:func:`inject_write_faults`, or ``ADMBENCH_WRITE_FAULT=ENOSPC`` in the environment of a child
process), so one test drives every writer through them.
"""

from __future__ import annotations

import contextlib
import errno as errno_codes
import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from admbench.errors import AdmbenchError

FAULT_ENV = "ADMBENCH_WRITE_FAULT"  # e.g. ENOSPC: every write of this process (and its children) fails


@dataclass
class _Fault:
    code: int
    after: int  # writes still allowed before the faults start
    match: str | None  # only paths whose text contains this


_FAULTS: list[_Fault] = []


@contextlib.contextmanager
def inject_write_faults(code: int | str, after: int = 0, match: str | None = None) -> Iterator[None]:
    """While the block runs, make every write (file, directory, published tree) whose path contains
    ``match`` fail with ``OSError(code)`` once ``after`` of them have gone through: the hook that
    tests the one-line report and the cleanup of every writer under a full or read-only disk."""
    fault = _Fault(getattr(errno_codes, code) if isinstance(code, str) else code, after, match)
    _FAULTS.append(fault)
    try:
        yield
    finally:
        _FAULTS.remove(fault)


def injected_fault(path: Path) -> None:
    """Raise the injected fault for a write of ``path``, if one applies (called by every write here,
    and by the writers of a temporary tree that is published whole, which write its files directly)."""
    env = os.environ.get(FAULT_ENV)
    if env:
        code = getattr(errno_codes, env.strip(), None)
        if isinstance(code, int):
            raise OSError(code, os.strerror(code), str(path))
    for fault in _FAULTS:
        if fault.match is not None and fault.match not in str(path):
            continue
        if fault.after > 0:
            fault.after -= 1
            continue
        raise OSError(fault.code, os.strerror(fault.code), str(path))


def os_error(exc: OSError, path: Path, doing: str = "cannot write") -> AdmbenchError:
    """One line for an operating-system error: the path it concerns (the error's own when it names
    another, e.g. the parent folder) and the error, e.g. ``OUT/x: cannot write: No space left on
    device (ENOSPC)``. Temporary names are reported as the final ``path``."""
    name = errno_codes.errorcode.get(exc.errno or 0, "")
    where = exc.filename if exc.filename and ".tmp-" not in os.fspath(exc.filename) else path
    reason = exc.strerror or str(exc)
    return AdmbenchError(f"{doing}: {reason}" + (f" ({name})" if name else ""), os.fsdecode(where))


def check_utf8_path(path: str | Path) -> None:
    """Refuse, in one line, an output path with bytes that are not UTF-8 (``\\xff``): pyarrow, polars
    and the MCAP writer take paths as UTF-8 text and cannot open it."""
    try:
        os.fspath(path).encode("utf-8")
    except UnicodeEncodeError:
        raise AdmbenchError("the path holds bytes that are not UTF-8 (shown as \\xNN); admbench writes only "
                            "to UTF-8 paths: choose another name", path) from None


def make_dirs(path: Path) -> Path:
    """``mkdir -p path``, an OS error as one line (e.g. a parent that is a file: ENOTDIR)."""
    path = Path(path)
    check_utf8_path(path)
    try:
        if not path.is_dir():
            injected_fault(path)
            path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # ``path`` itself is a file (a file under it would be ENOTDIR)
        raise AdmbenchError("cannot create the folder: it is a file, not a folder (ENOTDIR)", path) from None
    except OSError as exc:
        raise os_error(exc, path, "cannot create the folder") from None
    return path


def tmp_name(path: Path) -> Path:
    """A sibling temporary name, unique per process, that the final rename replaces."""
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (someone else's live process counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(path: Path) -> list[Path]:
    """Delete the ``.NAME.tmp-<pid>`` files of ``path`` whose writer no longer runs."""
    removed = []
    prefix = f".{path.name}.tmp-"
    for tmp in path.parent.glob(f"{prefix}*"):
        pid = tmp.name[len(prefix):]
        if pid.isdigit() and int(pid) != os.getpid() and not pid_alive(int(pid)):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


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
    make_dirs(path.parent)
    tmp = tmp_name(path)
    try:
        remove_stale_temps(path)
        write(tmp)
        injected_fault(path)
        fsync_path(tmp)
        os.replace(tmp, path)
        fsync_path(path.parent)
    except OSError as exc:
        raise os_error(exc, path) from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    return path


def write_stream_atomic(path: Path, write: Callable[[BinaryIO], object]) -> Path:
    """``write(fh)`` into an open binary file, atomically: for writers (``torch.save``) that report
    a full disk as an ``OSError`` only when they write through a Python file."""

    def through_file(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            write(fh)

    return write_atomic(path, through_file)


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
    try:
        injected_fault(out)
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
    except OSError as exc:
        raise os_error(exc, out) from None
