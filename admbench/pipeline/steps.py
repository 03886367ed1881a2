"""The pipeline's steps: each timed, with a completion marker in ``<work>/.pipeline/<step>.json``, so
that a rerun reuses a finished step unless a step upstream of it ran again."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from admbench.core.progress import Heartbeat
from admbench.pipeline.budget import Plan

MARKERS = ".pipeline"


@dataclass
class StepRecord:
    name: str
    seconds: float
    status: str  # "ran" | "reused"
    outputs: list[str] = field(default_factory=list)
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass
class PipelineResult:
    report: Path
    out: Path
    work: Path
    steps: list[StepRecord]
    plan: Plan
    total_seconds: float  # the run's wall clock: steps reused from an earlier call count with their time then
    headline: dict[str, Any]
    invocation_seconds: float = 0.0  # this call's own wall clock


def _write_json(path: Path, data: Any) -> None:
    from admbench.core.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(data, indent=2, default=str) + "\n")


class _Steps:
    """Timed steps with completion markers (see the module docstring)."""

    def __init__(self, work: Path, resume: bool, log: Callable[[str], None]) -> None:
        self.dir = work / MARKERS
        self.resume, self.log = resume, log
        self.records: list[StepRecord] = []
        self.redone = False  # a step ran: every later step depends on it, so none may be reused

    def run(self, name: str, outputs: list[Path], fn: Callable[[], dict[str, Any] | None],
            clear: bool = True) -> StepRecord:
        """Reuse a finished step (resume, marker and outputs there, nothing upstream redone), else run it.

        A step redone from scratch (``--fresh``, or an upstream step ran) first deletes its ``outputs``
        when ``clear``, so that training does not resume from the checkpoints of the run it replaces;
        a step that never finished keeps them (the training loop resumes from its last checkpoint)."""
        marker = self.dir / f"{name}.json"
        if self.resume and not self.redone and marker.is_file() and all(p.exists() for p in outputs):
            rec = StepRecord(**{**json.loads(marker.read_text()), "status": "reused"})
            self.log(f"[{name}] reused ({rec.seconds:.1f} s when it ran)")
            self.records.append(rec)
            return rec
        if clear and (not self.resume or self.redone or marker.is_file()):
            for p in outputs:
                p.unlink(missing_ok=True)
        marker.unlink(missing_ok=True)
        was_redone, self.redone = self.redone, True
        self.log(f"[{name}] ...")
        t0 = time.perf_counter()
        with Heartbeat(name, self.log):  # a line every few seconds in which the step itself reports nothing
            detail = fn() or {}
        if detail.pop("unchanged", False):  # it only verified outputs already there: later steps stay valid
            self.redone = was_redone
        rec = StepRecord(name, time.perf_counter() - t0, "ran", [str(p) for p in outputs], detail)
        _write_json(marker, {k: v for k, v in rec.__dict__.items() if k != "status"})
        self.log(f"[{name}] done in {rec.seconds:.1f} s")
        self.records.append(rec)
        return rec
