"""Reading a user's input file: a regular file, no larger than its kind can be, never through a link.

Raw inputs (scenario CSVs and Parquets, map archives) come from outside, so each is opened once
with ``O_NONBLOCK`` (a FIFO named like a scenario must not hang the open) and, for inputs that
must lie in the folder they were found in, ``O_NOFOLLOW`` (a link named ``1.csv`` or
``log_map_archive_<id>.json`` pointing at ``/etc/passwd`` is refused, and its target's text never
reaches an error message or ``errors.jsonl``). The size is taken from ``fstat`` of the opened file,
so an absurd file is refused before a byte of it is read: a 200 MB JSON costs one ``stat``, not
seconds and gigabytes of parsing.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from admbench.errors import AdmbenchError

LINK_HINT = "the folder holds the files themselves: copy it in"


def refuse_link(path: str | Path, name: str | Path | None = None) -> None:
    """Refuse ``path`` when it is a symbolic link (whatever it points at)."""
    if os.path.islink(path):
        raise AdmbenchError(f"is a symbolic link, not a regular file ({LINK_HINT})", name or path)


def refuse_link_out_of(path: str | Path, root: str | Path) -> None:
    """Refuse ``path`` when its real path (links resolved) lies outside ``root``'s real path."""
    real, real_root = Path(path).resolve(), Path(root).resolve()
    if not real.is_relative_to(real_root):
        raise AdmbenchError(f"is a symbolic link that leaves {root} (to {real}); {LINK_HINT}", path)


def read_capped(path: str | Path, limit: int, what: str, *, name: str | Path | None = None,
                follow_links: bool = True, missing: str | None = None) -> bytes:
    """The bytes of the regular file ``path``, refused unread when it holds more than ``limit`` bytes.

    ``what`` names the kind of file in messages ("a scenario CSV", "an AV2 map archive"); ``name`` is
    what messages call the file (default: the path). With ``follow_links=False`` a symbolic link is
    refused instead of opened. ``missing`` is the message for a file that does not exist (default:
    the system's words)."""
    shown = name or path
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | (0 if follow_links else getattr(os, "O_NOFOLLOW", 0))
    if not follow_links:
        refuse_link(path, shown)
    try:
        fd = os.open(path, flags)
    except OSError as exc:
        if exc.errno == errno.ELOOP and not follow_links:  # became a link since the check
            raise AdmbenchError(f"is a symbolic link, not a regular file ({LINK_HINT})", shown) from None
        if exc.errno == errno.ENOENT and missing:
            raise AdmbenchError(missing, shown) from None
        raise AdmbenchError(f"cannot read file: {exc.strerror or exc}", shown) from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        if not stat.S_ISREG(st.st_mode):
            raise AdmbenchError("not a regular file", shown)
        if st.st_size > limit:
            raise AdmbenchError(f"file holds {st.st_size} bytes, more than {what} can ({limit})", shown)
        try:
            # st_size + 1 bytes, not limit + 1: a read of n bytes allocates n first (64 MB per small file)
            data = fh.read(st.st_size + 1)
            if len(data) > st.st_size:  # grew since the stat: read on, up to the cap
                data += fh.read(limit + 1 - len(data))
        except OSError as exc:
            raise AdmbenchError(f"cannot read file: {exc.strerror or exc}", shown) from None
    if len(data) > limit:  # grew after the stat
        raise AdmbenchError(f"file holds more than {limit} bytes, more than {what} can", shown)
    return data


def size_within(path: str | Path, limit: int, what: str) -> None:
    """Refuse a file larger than ``limit`` bytes by its ``stat`` alone (for readers that open it themselves)."""
    try:
        size = os.stat(path).st_size
    except FileNotFoundError:
        raise AdmbenchError("file not found", path) from None
    except OSError as exc:
        raise AdmbenchError(f"cannot read file: {exc.strerror or exc}", path) from None
    if size > limit:
        raise AdmbenchError(f"file holds {size} bytes, more than {what} can ({limit})", path)
