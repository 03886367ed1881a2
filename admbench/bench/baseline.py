"""Side-by-side timing of two checkouts of admbench (``bench inference/train --baseline PATH``).

On a shared machine absolute times drift with the load from minute to minute, so a speed claim is
a ratio measured in one run: the code under test and the baseline each run in their own Python
process (``PYTHONPATH`` set to the checkout's root, so the same ``import admbench`` loads either
one), and the parent asks them in turns for blocks of timed calls, alternating which goes first.
Both see the same load, and the ratio of their medians is what ``--baseline`` reports.

The worker (:mod:`admbench.bench.timing_worker`, run by path from this checkout) touches only
APIs that the baseline has too, so the baseline needs no copy of it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from admbench.bench import timing_worker
from admbench.errors import AdmbenchError


class CodeWorker:
    """One Python process importing admbench from ``root``, answering :mod:`timing_worker` ops."""

    def __init__(self, root: Path, threads: int | None, label: str) -> None:
        root = Path(root).resolve()
        if not (root / "admbench" / "__init__.py").is_file():
            raise AdmbenchError("not an admbench checkout (no admbench/__init__.py)", root)
        self.label = label
        env = {**os.environ, "PYTHONPATH": str(root)}
        script = f"import runpy; runpy.run_path({str(Path(timing_worker.__file__))!r}, run_name='__main__')"
        args = [sys.executable, "-c", script] + ([str(threads)] if threads else [])
        self._proc = subprocess.Popen(args, env=env, cwd=str(root), stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True)

    def call(self, op: str, **kwargs: Any) -> Any:
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._proc.stdin.write(json.dumps({"op": op, **kwargs}) + "\n")
        self._proc.stdin.flush()
        line = self._proc.stdout.readline()
        if not line:
            raise AdmbenchError(f"the {self.label} worker exited during {op}")
        res = json.loads(line)
        if "error" in res:
            raise AdmbenchError(f"the {self.label} worker failed in {op}: {res['error']}")
        return res["ok"]

    def close(self) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        self._proc.wait(timeout=60)


def pair(baseline: Path, threads: int | None) -> tuple[CodeWorker, CodeWorker]:
    """(this checkout's worker, the baseline's worker)."""
    here = Path(__file__).resolve().parents[2]
    return CodeWorker(here, threads, "current"), CodeWorker(baseline, threads, "baseline")


def interleaved(workers: tuple[CodeWorker, CodeWorker], rounds: int, op: str, **kwargs: Any) -> list[list[Any]]:
    """``rounds`` calls of ``op`` on each worker, alternating which one goes first; results per worker."""
    out: list[list[Any]] = [[], []]
    for r in range(rounds):
        order = (0, 1) if r % 2 == 0 else (1, 0)
        for i in order:
            out[i].append(workers[i].call(op, **kwargs))
    return out
