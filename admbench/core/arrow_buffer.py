"""A file's bytes in memory that Arrow owns, for parsing with pyarrow from memory.

``pa.BufferReader(some_bytes)`` wraps a Python object: whichever thread drops the last reference
to it must take the GIL. A pyarrow worker that finishes decoding after the caller has given up
(a corrupt column raised, the command exits) can do so during interpreter shutdown, when taking
the GIL ends the thread by forced unwinding through C++ and the process aborts
(``terminate called without an active exception``). Memory from Arrow's own pool is freed by
whoever holds it last without touching Python, so no exit path depends on when pyarrow's threads
finish.
"""

from __future__ import annotations

import os

import pyarrow as pa


def read_arrow_buffer(path: str | os.PathLike[str]) -> tuple[pa.Buffer, os.stat_result]:
    """The whole of ``path`` in an Arrow-allocated buffer, with the ``fstat`` of the open handle
    (the size, inode and mtime of the very bytes read). Raises ``FileNotFoundError`` /
    ``OSError`` like ``open``."""
    with open(path, "rb") as fh:
        st = os.fstat(fh.fileno())
        buf = pa.allocate_buffer(st.st_size)
        view = memoryview(buf)  # type: ignore[arg-type]  # Arrow buffers export a writable view
        got = fh.readinto(view)
        while got < st.st_size:  # a short read (a network file system): keep reading
            n = fh.readinto(view[got:])
            if not n:  # the file shrank while being read: hand back what is there
                return buf.slice(0, got), st
            got += n
        view.release()
    return buf, st


def arrow_memory(data: bytes) -> pa.Buffer:
    """A copy of ``data`` in Arrow-owned memory (one memcpy: microseconds for a scenario file)."""
    buf = pa.allocate_buffer(len(data))
    memoryview(buf).cast("B")[:] = data  # type: ignore[arg-type]
    return buf
