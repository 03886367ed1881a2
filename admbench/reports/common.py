"""One table on disk: Markdown + CSV (+ JSON with everything, + PNG where there is a figure), with
the device, the machine and the exact command recorded beside the numbers.

Published numbers (``--paper``) are kept in separate rows whose ``source`` column names the paper's
table, and in their own clearly titled Markdown section, so they can never be mistaken for ours.
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from admbench.core.atomic import make_dirs, write_atomic
from admbench.core.paths import shown_command

OURS = "admbench (measured)"
FORECAST_NOTE = ("minFDE@1: minFDE of the most probable forecast alone (the ranking; a model without "
                 "probabilities gives its first); diversity_m: mean pairwise distance between the K final points; "
                 "smooth_m: mean norm of the second difference of the K forecasts (metres per step squared), "
                 "smooth_gt_m: the same of the ground-truth futures.")
SMOKE_TEST = ("**Smoke test (`--quick`): a few scenes and steps to check that the pipeline runs. "
              "Its numbers are not results.**")


@dataclass
class Table:
    """A table's rows (ours and, optionally, the paper's) and the notes that say how it was made."""

    name: str
    title: str
    columns: list[str]
    rows: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    paper_rows: list[dict[str, Any]] = field(default_factory=list)
    paper_source: str = ""
    figure: Callable[[Path], None] | None = None  # writes the PNG at the given path
    meta: dict[str, Any] = field(default_factory=dict)


def fmt(value: Any) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "–"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int | np.integer):
        return f"{int(value):,}"
    if isinstance(value, float | np.floating):
        return f"{float(value):.4f}" if abs(value) < 100 else f"{float(value):.1f}"
    return str(value)


def _md_table(columns: Sequence[str], rows: Sequence[dict[str, Any]]) -> list[str]:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c)) for c in columns) + " |" for r in rows]
    return lines


def markdown(table: Table, with_paper: bool) -> str:
    m = table.meta
    machine = m.get("machine", {})
    lines = [SMOKE_TEST, ""] if m.get("smoke_test") else []
    lines += [f"# {table.title}", "", f"## Ours ({OURS})", "", *_md_table(table.columns, table.rows), ""]
    if with_paper:
        lines += [f"## Paper (published numbers, not measured here): {table.paper_source}", ""]
        if table.paper_rows:
            cols = [c for c in table.columns if any(c in r for r in table.paper_rows)]
            lines += [*_md_table(cols, table.paper_rows), ""]
        else:
            lines += ["(no published numbers for this table)", ""]
    if table.notes:
        lines += ["## Notes", "", *[f"- {n}" for n in table.notes], ""]
    lines += [
        "## How this was made",
        "",
        f"- device: {m.get('device')} ({machine.get('cuda_device') or machine.get('cpu')}, "
        f"{machine.get('cores')} cores, {machine.get('torch_threads')} torch thread"
        f"{'' if machine.get('torch_threads') == 1 else 's'}, torch {machine.get('torch')})",
        f"- command: `{m.get('command')}`",
        f"- admbench {m.get('admbench_version')} at {m.get('git_revision')}, {m.get('created')}",
        "",
    ]
    return "\n".join(lines)


def csv_text(table: Table, with_paper: bool) -> str:
    cols = ["source", *table.columns]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in table.rows:
        w.writerow({"source": OURS, **r})
    if with_paper:
        for r in table.paper_rows:
            w.writerow({"source": f"paper: {table.paper_source}", **r})
    return buf.getvalue()


def write_table(table: Table, out: str | Path, with_paper: bool = False, command: str | None = None,
                device: str | None = None, smoke_test: bool = False) -> dict[str, Path]:
    """Write ``<out>/<name>.md``, ``.csv``, ``.json`` (and ``.png``); returns the paths.

    ``smoke_test`` (a ``--quick`` run): the Markdown's first line says that the numbers are not
    results, and the JSON's ``meta.smoke_test`` is true."""
    from admbench.core.provenance import machine_description, provenance

    out = Path(out)
    make_dirs(out)
    table.meta.update({
        "command": shown_command(command) if command else "(library call)",
        "device": device,
        "smoke_test": bool(smoke_test),
        "machine": machine_description(),
        "created": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        **provenance(),
    })
    stem = out / table.name
    paths = {
        "markdown": write_atomic(stem.with_suffix(".md"), lambda p: p.write_text(markdown(table, with_paper))),
        "csv": write_atomic(stem.with_suffix(".csv"), lambda p: p.write_text(csv_text(table, with_paper))),
    }
    if table.figure is not None:
        paths["png"] = write_atomic(stem.with_suffix(".png"), table.figure)
    record = {"name": table.name, "title": table.title, "columns": table.columns, "rows": table.rows,
              "notes": table.notes, "meta": table.meta}
    if with_paper:
        record.update({"paper_source": table.paper_source, "paper_rows": table.paper_rows})
    paths["json"] = write_atomic(stem.with_suffix(".json"),
                                 lambda p: p.write_text(json.dumps(record, indent=2, default=str) + "\n"))
    return paths


def parameter_count(module: torch.nn.Module | None) -> int | None:
    return None if module is None else int(sum(p.numel() for p in module.parameters()))


def parse_named(specs: Sequence[str], what: str = "--checkpoint") -> list[tuple[str, str]]:
    """``NAME=PATH`` pairs (a bare PATH is named by its file stem)."""
    from admbench.errors import AdmbenchError

    out = []
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep:
            name, path = Path(spec).stem, spec
        if not name or not path:
            raise AdmbenchError(f"{what} {spec!r}: expected NAME=PATH")
        out.append((name, path))
    names = [n for n, _ in out]
    if len(set(names)) != len(names):
        raise AdmbenchError(f"{what}: names must be unique, got {names}")
    return out
