"""The worker pool: shard tasks run inline or in processes, with a bound on tasks in flight; a
shard cut into pieces is written by one worker once all its pieces are back."""

from __future__ import annotations

import multiprocessing
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from admbench.convert.options import ConvertOptions, ShardTask
from admbench.convert.scenes import convert_files
from admbench.convert.worker import _init_worker, _load_maps
from admbench.convert.write import convert_shard, write_shard
from admbench.errors import AdmbenchError


class _Runner:
    """Submits shard tasks (inline, or to a process pool) with a bound on tasks in flight.

    With fewer shards than twice the workers (a small dataset, or few splits), each shard's files
    are cut into :func:`pieces_per_shard` pieces converted by different workers; when all pieces
    of a shard are back, one worker writes the shard from their scenes in file order, so the files
    are those a single worker would write."""

    def __init__(self, workers: int, hdmap: Any) -> None:
        self.hdmap = hdmap
        self.out: Path | None = None
        self.options: ConvertOptions | None = None
        self.on_done: Callable[[dict[str, Any]], None] = lambda record: None
        self.pool: ProcessPoolExecutor | None = None
        self.pending: set[Future] = set()
        self.limit = workers + 1
        self.warm: list[float] = []  # when each worker finished its warm-up (perf_counter)
        self.workers = workers
        self.deferred: list[ShardTask] | None = None  # tasks held by defer(), submitted by release()
        self._starting: threading.Thread | None = None
        self._start_error: BaseException | None = None
        if workers > 1:
            # Starting a worker waits for the fork server's preload (torch: seconds), so the pool is
            # started in a thread and the parent lists the inputs meanwhile (an archive listing is a
            # full decompression pass). That thread loads the HD map once, while the fork server
            # imports, and hands the loaded cities to every worker (pickled arrays: ~0.1 s for both
            # cities against ~2 s to parse them again in each worker, after its imports).
            self._starting = threading.Thread(target=self._start_pool, args=(workers, hdmap), daemon=True,
                                              name="admbench-convert-pool")
            self._starting.start()

    def _start_pool(self, workers: int, hdmap: Any) -> None:
        try:
            context = _mp_context()
            if context.get_start_method() == "forkserver":
                from multiprocessing import forkserver

                forkserver.ensure_running()  # its preload runs while this thread loads the map
            cities = hdmap.load_all() if hdmap is not None else None
            pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                                       initargs=(hdmap, cities))
            self.pool = pool
            self.pending = {pool.submit(_load_maps) for _ in range(workers)}  # one warm-up per worker
            for fut in self.pending:
                fut.add_done_callback(lambda _: self.warm.append(time.perf_counter()))
        except BaseException as exc:  # re-raised by _ready in the parent's thread
            self._start_error = exc

    def _ready(self) -> None:
        """Wait until the pool is started (a no-op without one)."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        if self._start_error is not None:
            error, self._start_error = self._start_error, None
            raise error

    def bind(self, out: Path, options: ConvertOptions, on_done: Callable[[dict[str, Any]], None],
             pieces: int = 1) -> None:
        self.out, self.options, self.on_done, self.pieces = out, options, on_done, pieces
        self.parts: dict[tuple[str, int], list[Any]] = {}  # shard -> its pieces' results (None: not back)
        self.piece_of: dict[Future, tuple[ShardTask, int]] = {}

    def defer(self) -> None:
        """Hold the tasks submitted from now on until :meth:`release` (only when their files are
        already in memory: holding them costs nothing then)."""
        self.deferred = []

    def release(self) -> None:
        """Submit the held tasks, the largest first (longest-processing-time order): the last tasks
        to finish are then the small ones, and the workers finish together. The files of the tasks,
        and so the shards, do not depend on the order."""
        held, self.deferred = self.deferred or [], None
        held.sort(key=lambda t: len(t.files), reverse=True)  # stable: equal sizes keep their order
        while held:  # popped as submitted: a task's files leave the parent once its worker has them
            self.submit(held.pop(0))

    def submit(self, task: ShardTask) -> None:
        if self.deferred is not None:
            self.deferred.append(task)
            return
        self._ready()
        if self.pool is None:
            self.on_done(convert_shard(task, self.out, self.options, self.hdmap))
            return
        n = min(self.pieces, len(task.files))
        if n <= 1:
            self._submit(convert_shard, task, self.out, self.options)
            return
        cuts = [len(task.files) * i // n for i in range(n + 1)]
        self.parts[(task.split, task.index)] = [None] * n
        for i in range(n):
            piece = ShardTask(task.split, task.index, task.seq_ids, task.files[cuts[i]:cuts[i + 1]])
            self.piece_of[self._submit(convert_files, piece, self.options)] = (task, i)
        task.files = []

    def _submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        while len(self.pending) >= self.limit:
            self._drain(FIRST_COMPLETED)
        fut = self.pool.submit(fn, *args)
        self.pending.add(fut)
        return fut

    def _drain(self, how: str) -> None:
        done, self.pending = wait(self.pending, return_when=how)
        for fut in done:
            try:
                result = fut.result()  # re-raises a worker's AdmbenchError
            except BrokenProcessPool as exc:
                raise AdmbenchError("a conversion worker died (killed, or out of memory); rerun to resume") from exc
            if fut in self.piece_of:
                self._piece_done(*self.piece_of.pop(fut), result)
            elif result is not None:  # None: a warm-up
                self.on_done(result)

    def _piece_done(self, task: ShardTask, i: int, result: tuple[list[Any], list[dict]]) -> None:
        parts = self.parts[(task.split, task.index)]
        parts[i] = result
        if all(p is not None for p in parts):
            del self.parts[(task.split, task.index)]
            scenes = [s for p in parts for s in p[0]]
            errors = [e for p in parts for e in p[1]]
            self.pending.add(self.pool.submit(write_shard, task, scenes, errors, self.out, self.options))

    def finish(self) -> None:
        self._ready()
        if self.pool is not None:
            while self.pending:
                self._drain(FIRST_COMPLETED)

    def close(self) -> None:
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None


def _mp_context() -> multiprocessing.context.BaseContext:
    """forkserver where available (workers fork from a clean, preloaded server: fast, thread-safe), else spawn."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["admbench.convert.convert", "admbench.datasets.argoverse1.csv_reader",
                                    "admbench.datasets.argoverse2.load",
                                    "admbench.scene.frames", "admbench.shards.parquet",
                                    "admbench.shards.mcap"])
        return ctx
    return multiprocessing.get_context("spawn")
