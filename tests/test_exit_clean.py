"""A failed read leaves nothing native behind: no exit path can abort the interpreter.

pyarrow decodes columns on its own threads; one of them may drop its last reference to the input
bytes after the caller has already raised. Shard and scenario bytes therefore live in Arrow-owned
memory (``admbench.core.arrow_buffer``), which any thread may free without the GIL; these tests
hold that, and run the corrupt-shard error path of a command many times to see it exit cleanly.
"""

from __future__ import annotations

import gc
import os
import subprocess
import sys
import time
from pathlib import Path

import pyarrow as pa
import pytest

from admbench.core.arrow_buffer import arrow_memory, read_arrow_buffer
from admbench.shards.errors import ShardCorrupt
from admbench.shards.shardset import ShardSet
from tests.test_shardset import _flip, shard_dir  # noqa: F401  (the fixture)

REPO = Path(__file__).resolve().parents[1]

# the error path of `admbench eval` on a corrupt val shard, without the model (open, read, refuse),
# run by 50 children forked from one interpreter that imported admbench once: each child exits
# through the interpreter's full shutdown, where a late native release would abort it
_FORK_50 = """
import os, sys
import torch  # what the read imports on first use, loaded once here rather than in every child
import admbench.shards.parquet
from admbench.shards.errors import ShardCorrupt
from admbench.shards.shardset import ShardSet

def child():
    pid = os.fork()
    if pid == 0:
        try:
            list(ShardSet.open(sys.argv[1]).iter_scenes("val"))
        except ShardCorrupt:
            sys.exit(2)
        sys.exit(0)
    return pid

codes = []
for _ in range(25):  # two children at a time
    pids = [child(), child()]
    codes += [os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for pid in pids]
print(" ".join(map(str, codes)))
"""


def test_arrow_buffer_holds_the_file_in_arrow_memory(tmp_path: Path) -> None:
    path = tmp_path / "bytes.bin"
    path.write_bytes(os.urandom(100_000))
    before = pa.total_allocated_bytes()
    buf, st = read_arrow_buffer(path)
    assert buf.to_pybytes() == path.read_bytes() and st.st_size == 100_000
    assert pa.total_allocated_bytes() - before >= 100_000  # Arrow's pool owns it, not a Python object
    copy = arrow_memory(path.read_bytes())  # what the AV2 scenario reader parses
    assert copy.to_pybytes() == path.read_bytes() and pa.total_allocated_bytes() - before >= 200_000
    del buf, copy
    gc.collect()
    assert pa.total_allocated_bytes() == before


def test_shard_bytes_are_parsed_from_arrow_memory(shard_dir: Path) -> None:  # noqa: F811
    shards = ShardSet.open(shard_dir)
    file = shards.split("val").shards[0].file("parquet")
    seen = shards._parse(file, lambda path, data: (type(data), data.size, pa.total_allocated_bytes()))
    assert seen[0] is pa.Buffer and seen[2] >= seen[1] == file.nbytes


def test_a_failed_read_leaves_no_native_work_pending(shard_dir: Path) -> None:  # noqa: F811
    _flip(shard_dir / "val" / "val-00001.parquet")
    gc.collect()
    before = pa.total_allocated_bytes()
    with pytest.raises(ShardCorrupt, match="sha256 differs"):
        list(ShardSet.open(shard_dir).iter_scenes("val"))
    gc.collect()
    deadline = time.monotonic() + 5.0  # a pyarrow worker may still be dropping its last slices
    while pa.total_allocated_bytes() > before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert pa.total_allocated_bytes() <= before
    import threading

    assert [t for t in threading.enumerate() if t is not threading.main_thread() and t.is_alive()
            and t.name.startswith("Thread-")] == []  # the hashing thread was joined


def test_the_corrupt_shard_error_path_exits_cleanly_50_times(shard_dir: Path) -> None:  # noqa: F811
    _flip(shard_dir / "val" / "val-00001.parquet")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-c", _FORK_50, str(shard_dir)], capture_output=True, text=True,
                          env=env, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    codes = done.stdout.split()
    assert len(codes) == 50 and set(codes) == {"2"}, (codes, done.stderr[-2000:])
