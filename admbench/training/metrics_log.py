"""Per-epoch metrics as JSON lines (the record) and CSV (for spreadsheets), one row per epoch.

Both files are rewritten whole and atomically after every epoch (a few hundred bytes per epoch, so
rewriting costs nothing next to an epoch): a kill at any moment leaves the previous complete file,
never a torn last line that the resumed run would choke on.  The CSV's columns are the union of
every epoch's keys even when, say, validation starts late.  A resumed run first drops rows of
epochs at or after the one it resumes, which a killed run may have logged before its last
checkpoint landed.  A JSONL file torn by an older admbench (which appended in place) loses only its
unparseable last line, with a note on stderr; a bad line elsewhere is refused naming the file.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path
from typing import Any

from admbench.errors import AdmbenchError


class MetricsLog:
    def __init__(self, run_dir: Path, stage: int, csv: bool = True) -> None:
        self.jsonl = run_dir / f"metrics-stage{stage}.jsonl"
        self.csv = run_dir / f"metrics-stage{stage}.csv"
        self.write_csv = csv  # ``train --logger none``: the JSONL alone

    def rows(self) -> list[dict[str, Any]]:
        if not self.jsonl.exists():
            return []
        lines = [line for line in self.jsonl.read_text(errors="replace").splitlines() if line.strip()]
        rows = []
        for number, line in enumerate(lines, 1):
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, RecursionError):
                row = None
            if isinstance(row, dict) and "epoch" in row:
                rows.append(row)
            elif number == len(lines):  # the torn last line of a run killed mid-append
                print(f"note: {self.jsonl}: dropped an incomplete last line (a killed run's)", file=sys.stderr)
            else:
                raise AdmbenchError(f"line {number} is not an epoch record (corrupt metrics log)", self.jsonl)
        return rows

    def truncate_from(self, epoch: int) -> None:
        """Keep only rows of epochs before ``epoch`` (0-based)."""
        if not self.jsonl.exists():
            return
        rows = [r for r in self.rows() if int(r["epoch"]) < epoch]
        _write_atomic(self.jsonl, "".join(json.dumps(r) + "\n" for r in rows))
        self._write_csv(rows)

    def append(self, row: dict[str, Any]) -> None:
        rows = [*self.rows(), row]
        _write_atomic(self.jsonl, "".join(json.dumps(r) + "\n" for r in rows))
        self._write_csv(rows)

    def _write_csv(self, rows: list[dict[str, Any]]) -> None:
        if not self.write_csv:
            return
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
