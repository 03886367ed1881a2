"""TensorBoard events beside the metrics record: ``train --logger tensorboard`` writes RUN/tb/stage{k}/.

The JSONL (:mod:`admbench.training.metrics_log`) stays the record that resume and reports read; the
events are a view of the same numbers for TensorBoard. Each epoch row is written as it is appended
to the JSONL, every numeric key as ``epoch/<key>`` at the row's optimiser step, and each optimiser
step adds ``train/loss`` (that step's total loss) and ``train/lr`` (the rate the step used).
Values are stored as float64 tensor summaries (``double_precision``), so the event reader returns
the JSONL's numbers bit for bit rather than their float32 roundings.

A resumed run first rewrites the stage's event files without the events after its resume step
(steps are counted after the update, so the resume step's own events belong to the checkpoint), which a killed run logged after its last checkpoint (the JSONL drops those rows too); the
files themselves are cut rather than relying on a reader's purge of restarts, which TensorBoard's
event reader applies to float32 scalars only. A fresh run of the stage replaces the stage's event
files, as it replaces its JSONL.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from admbench.errors import AdmbenchError


def tb_dir(run_dir: Path, stage: int) -> Path:
    """Where ``--logger tensorboard`` writes a stage's events (``tensorboard --logdir RUN/tb``)."""
    return Path(run_dir) / "tb" / f"stage{stage}"


class EventLog:
    """A SummaryWriter on RUN/tb/stage{k}, or nothing at all when ``enabled`` is false."""

    def __init__(self, run_dir: Path, stage: int, *, enabled: bool, resume_step: int | None) -> None:
        self.writer = None
        if not enabled:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as exc:
            raise AdmbenchError("--logger tensorboard needs the tensorboard package "
                                "(pip install 'admbench[tensorboard]')") from exc
        folder = tb_dir(run_dir, stage)
        # (the caller holds the stage's run lock: no other training writes these files meanwhile)
        for old in sorted(folder.glob("events.out.tfevents.*")):
            if resume_step is None:
                old.unlink()
            else:
                _drop_from(old, resume_step)
        folder.mkdir(parents=True, exist_ok=True)
        self.writer = SummaryWriter(log_dir=str(folder))

    def _scalar(self, tag: str, value: float, step: int) -> None:
        self.writer.add_scalar(tag, float(value), global_step=step, new_style=True, double_precision=True)

    def step(self, step: int, loss: float, lr: float) -> None:
        """One optimiser step: its loss and the learning rate it ran with."""
        if self.writer is None:
            return
        self._scalar("train/loss", loss, step)
        self._scalar("train/lr", lr, step)

    def epoch(self, row: Mapping[str, Any]) -> None:
        """One JSONL row: each numeric value as ``epoch/<key>`` at the row's step; flushed at once."""
        if self.writer is None:
            return
        step = int(row["step"])
        for key, value in row.items():
            if key != "step" and isinstance(value, int | float) and not isinstance(value, bool):
                self._scalar(f"epoch/{key}", value, step)
        self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def _drop_from(path: Path, step: int) -> None:
    """Rewrite one event file (atomically) without its summaries after ``step``."""
    import io

    from tensorboard.backend.event_processing.event_file_loader import RawEventFileLoader
    from tensorboard.compat.proto.event_pb2 import Event
    from tensorboard.summary.writer.record_writer import RecordWriter

    from admbench.core.atomic import write_bytes_atomic

    kept, dropped = io.BytesIO(), 0
    out = RecordWriter(kept)
    for record in RawEventFileLoader(str(path)).Load():
        event = Event.FromString(record)
        if event.HasField("summary") and event.step > step:
            dropped += 1
        else:
            out.write(record)
    if dropped:
        write_bytes_atomic(path, kept.getvalue())
