"""Per-epoch metrics as JSON lines (the record) and CSV (for spreadsheets), one row per epoch.

The JSONL file is appended; the CSV is regenerated from it after every epoch (atomically), so its
columns are the union of every epoch's keys even when, say, validation starts late.  A resumed run
first drops rows of epochs at or after the one it resumes, which a killed run may have logged
before its last checkpoint landed.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any


class MetricsLog:
    def __init__(self, run_dir: Path, stage: int) -> None:
        self.jsonl = run_dir / f"metrics-stage{stage}.jsonl"
        self.csv = run_dir / f"metrics-stage{stage}.csv"

    def rows(self) -> list[dict[str, Any]]:
        if not self.jsonl.exists():
            return []
        return [json.loads(line) for line in self.jsonl.read_text().splitlines() if line.strip()]

    def truncate_from(self, epoch: int) -> None:
        """Keep only rows of epochs before ``epoch`` (0-based)."""
        if not self.jsonl.exists():
            return
        rows = [r for r in self.rows() if int(r["epoch"]) < epoch]
        _write_atomic(self.jsonl, "".join(json.dumps(r) + "\n" for r in rows))
        self._write_csv(rows)

    def append(self, row: dict[str, Any]) -> None:
        with open(self.jsonl, "a") as fh:
            fh.write(json.dumps(row) + "\n")
        self._write_csv(self.rows())

    def _write_csv(self, rows: list[dict[str, Any]]) -> None:
        columns: list[str] = []
        for r in rows:
            columns += [k for k in r if k not in columns]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        _write_atomic(self.csv, buf.getvalue())


def _write_atomic(path: Path, text: str) -> None:
    from admbench.core.atomic import write_text_atomic

    write_text_atomic(path, text)
