"""Feeding the pool: a split's files streamed out of its source into shard buffers, a shard submitted
once complete, the buffered bytes capped (shards left out are taken on a further pass)."""

from __future__ import annotations

from typing import Any

from admbench.convert.options import ShardTask
from admbench.convert.pool import _Runner
from admbench.errors import AdmbenchError


def _stream_split(source: Any, tasks: list[ShardTask], runner: _Runner, buffer_bytes: int) -> None:
    """Stream one split's files into shard buffers, submitting each shard once complete; loop
    over passes while some shards had to be left out because the buffer was full."""
    todo = list(tasks)
    while todo:
        shard_of = {sid: t for t in todo for sid in t.seq_ids}
        active: set[int] = set()  # id() of tasks accepting files this pass
        tainted: set[int] = set()  # tasks that lost a file this pass
        submitted: set[int] = set()
        held = 0
        for f in source.iter_files(set(shard_of)):
            task = shard_of.get(f.seq_id)
            if task is None:
                continue
            key = id(task)
            if key not in active:
                if key in tainted or (held + len(f.data) > buffer_bytes and active):
                    tainted.add(key)
                    continue
                active.add(key)
            task.files.append(f)
            task.nbytes += len(f.data)
            held += len(f.data)
            if len(task.files) == len(task.seq_ids):
                task.files.sort(key=lambda x: x.seq_id)
                active.discard(key)
                submitted.add(key)
                held -= task.nbytes
                files, task.files, task.nbytes = task.files, [], 0  # the buffer goes with the submitted copy
                runner.submit(ShardTask(task.split, task.index, task.seq_ids, files))
        incomplete = [t for t in todo if id(t) not in submitted and id(t) not in tainted]
        if incomplete:
            t = incomplete[0]
            got = {f.seq_id for f in t.files}
            lost = [s for s in t.seq_ids if s not in got]
            raise AdmbenchError(f"split {t.split}: scene(s) {lost[:5]} were listed but their files could not be "
                                "read back (source changed or truncated?)")
        todo = [t for t in todo if id(t) in tainted]
        for t in todo:
            t.files, t.nbytes = [], 0
