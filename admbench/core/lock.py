"""The one lock every writing command takes: two runs never write the same output at once.

A lock is an ``flock`` on a small file that records the holder's pid and command. The kernel drops
an ``flock`` when its process dies (``kill -9`` included), so a lock file left by a dead process is
not held and the next run takes it over; nothing has to guess from a pid whether the holder still
runs. The file is removed on release, and a taker checks that the file it locked is still the one
at the path (a release may have removed it in between), so two runs can never both believe they
hold one lock.

The lock of an output ``OUT`` (a folder or a file) lives beside it, ``.<name>.lock`` in its parent,
so that it survives ``OUT`` itself being replaced by a finished tree (synth, publish_tree). A
refusal is one line: which command holds it and its pid (:class:`LockHeld`, exit status 2).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from admbench.errors import AdmbenchError


class LockHeld(AdmbenchError):
    """Another process (or an earlier, still open, call of this one) writes the same output."""


def lock_path(target: str | Path, key: str = "") -> Path:
    """Where the lock of output ``target`` lives: ``.<name>[.<key>].lock`` beside it (links resolved,
    so two spellings of one output share its lock)."""
    target = Path(target).resolve()
    name = target.name or "root"
    return target.parent / f".{name}{'.' + key if key else ''}.lock"


def _holder(path: Path) -> tuple[int | None, str]:
    """The pid and command recorded in a lock file (None, "" when unreadable or not yet written)."""
    try:
        first, _, rest = path.read_text(encoding="utf-8", errors="replace").partition("\n")
    except OSError:
        return None, ""
    return (int(first) if first.strip().isdigit() else None), rest.strip()


def _refusal(lock: Path, what: str) -> str:
    """The one line of a refusal: the holder's command and pid, from the lock file or, when the lock
    is held shared (a conversion's partitions, which record no pid there), from their own locks."""
    from admbench.core.atomic import pid_alive

    pid, command = _holder(lock)
    shown = lock.name
    if pid is None or not pid_alive(pid):  # the file may still name a dead earlier holder
        pid, command = None, ""
        for part in sorted(lock.parent.glob(f"{lock.name[:-len('.lock')]}.*.lock")):
            part_pid, part_command = _holder(part)
            if part_pid is not None and pid_alive(part_pid):
                pid, command, shown = part_pid, part_command, part.name
                break
    who = f"{command or 'another admbench command'} (pid {pid})" if pid else "another admbench command"
    return (f"{who} is writing here; wait for it to finish or stop it, then run {what} again "
            f"(lock: {shown})")


def _same_file(fd: int, path: Path) -> bool:
    """Whether the open file ``fd`` is still the file at ``path`` (not removed or replaced)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


@contextlib.contextmanager
def hold_lock(lock: str | Path, what: str, target: str | Path | None = None, shared: bool = False
              ) -> Iterator[Path]:
    """Hold the lock file ``lock`` for ``what`` (e.g. ``"admbench convert"``) while the block runs.

    Raises :class:`LockHeld` naming ``target`` (default: the lock's folder) and the holder's pid
    when another open lock holds it, and a one-line :class:`AdmbenchError` when the lock file
    cannot be created (a read-only or full disk, a path under a file). ``shared``: any number of
    shared holders at once, none beside an exclusive one (a shared holder records no pid and leaves
    the file in place; the next exclusive holder removes it)."""
    import fcntl

    from admbench.core.atomic import check_utf8_path, make_dirs, os_error

    lock = Path(lock)
    shown = Path(target) if target is not None else lock.parent
    check_utf8_path(shown)
    make_dirs(lock.parent)
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)  # no O_TRUNC: the holder's pid stays readable
        except OSError as exc:
            raise os_error(exc, lock, "cannot create the lock file") from None
        try:
            fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise LockHeld(_refusal(lock, what), shown) from None
        except OSError as exc:  # pragma: no cover - a file system without flock
            os.close(fd)
            raise os_error(exc, lock, "cannot lock") from None
        if _same_file(fd, lock):
            break
        os.close(fd)  # the holder released and removed it between our open and our flock: try again
    try:
        if not shared:
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n{what}\n".encode())
            except OSError as exc:
                raise os_error(exc, lock, "cannot write the lock file") from None
        yield lock
    finally:
        with contextlib.suppress(OSError):
            if not shared and _same_file(fd, lock):
                os.unlink(lock)  # while still locked: a waiting taker then sees another file and retries
        os.close(fd)


@contextlib.contextmanager
def output_lock(target: str | Path, what: str, key: str = "") -> Iterator[Path]:
    """Hold the lock of output ``target`` (a folder or a file) for command ``what``. ``key``: one of
    several writers that may share the output (a conversion's partitions): each holds the output's
    lock shared and its own ``key`` lock exclusively, so partitions run side by side while a writer
    of the whole output (no key) excludes them all."""
    if not key:
        with hold_lock(lock_path(target), what, target=target) as lock:
            yield lock
        return
    with hold_lock(lock_path(target), what, target=target, shared=True):
        with hold_lock(lock_path(target, key), what, target=target) as lock:
            yield lock


@contextlib.contextmanager
def output_locks(targets: list[str | Path], what: str) -> Iterator[None]:
    """Hold the locks of several outputs (each distinct folder once) for one command."""
    seen: dict[Path, str | Path] = {}
    for t in targets:
        seen.setdefault(Path(t).resolve(), t)
    with contextlib.ExitStack() as stack:
        for t in seen.values():
            stack.enter_context(output_lock(t, what))
        yield
