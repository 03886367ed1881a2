"""Run-to-run spread: the same tables from runs that differ only in their seed, side by side.

Reads ``tables/{accuracy,inference-time,ablation,robustness,fast-samplers}.csv`` of each pipeline output folder
(``report.md``'s siblings), keeps the measured rows, matches them by what identifies a row (method,
steps, estimator and K, noise std, NFE) and writes, per row and metric, every run's value, their mean,
their sample standard deviation and their range (max - min). With two or three seeds these say how far
apart honest runs land, not a confidence interval.
"""

from __future__ import annotations

import csv
import statistics
from collections.abc import Sequence
from pathlib import Path

from admbench.errors import AdmbenchError
from admbench.reports.common import OURS as MEASURED

# table -> (columns that identify a row, metrics compared)
TABLE_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "accuracy": (("method",), ("minADE", "minFDE", "minFDE@1", "MR", "brier-minFDE", "diversity_m", "smooth_m")),
    "inference-time": (("method", "steps"), ("minADE", "minFDE", "MR", "ms")),
    "ablation": (("estimator", "K"), ("minADE", "minFDE", "MR")),
    "robustness": (("method", "noise_std"), ("minADE", "minFDE", "MR")),
    "fast-samplers": (("method", "nfe"), ("minADE", "minFDE", "minFDE@1", "MR", "smooth_m", "ms")),
}
# tables that older pipeline folders lack: compared only when every run has them
OPTIONAL = frozenset({"fast-samplers"})


def _read(path: Path) -> list[dict[str, str]]:
    try:
        with open(path, newline="") as fh:
            return [row for row in csv.DictReader(fh) if row.get("source", MEASURED) == MEASURED]
    except OSError as exc:
        raise AdmbenchError(f"cannot read the table ({exc.strerror})", path) from None


def seed_spread(runs: Sequence[Path]) -> list[dict[str, object]]:
    """One row per (table, row key, metric) present in every run: values, mean, sd, range."""
    if len(runs) < 2:
        raise AdmbenchError("seed spread needs at least two pipeline output folders")
    rows: list[dict[str, object]] = []
    for table, (keys, metrics) in TABLE_KEYS.items():
        paths = [Path(run) / "tables" / f"{table}.csv" for run in runs]
        if table in OPTIONAL and not all(p.is_file() for p in paths):
            continue
        per_run = []
        for path in paths:
            if not path.is_file():
                raise AdmbenchError(f"no {table} table (is this a pipeline output folder?)", path)
            per_run.append({tuple(r.get(k, "") for k in keys): r for r in _read(path)})
        for key in per_run[0]:
            if not all(key in p for p in per_run):
                continue
            for metric in metrics:
                cells = [p[key].get(metric, "") for p in per_run]
                if any(c in ("", "–", None) for c in cells):
                    continue
                values = [float(c) for c in cells]
                rows.append({"table": table, "row": " / ".join(k for k in key if k), "metric": metric,
                             "values": values, "mean": sum(values) / len(values),
                             "sd": statistics.stdev(values), "range": max(values) - min(values)})
    return rows


def write_spread(runs: Sequence[Path], out: Path,
                 metrics: Sequence[str] = ("minFDE", "minFDE@1", "MR", "smooth_m", "ms")) -> tuple[Path, Path]:
    """``out``.md (the ``metrics`` named) and ``out``.csv (all of them); returns both paths."""
    rows = seed_spread(runs)
    names = [Path(r).name for r in runs]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    md, csv_path = out.with_suffix(".md"), out.with_suffix(".csv")
    lines = [f"### Run-to-run spread over {len(runs)} runs ({', '.join(names)})", "",
             "| table | row | metric | " + " | ".join(names) + " | mean | sd | range |",
             "|---|---|---|" + "---|" * len(names) + "---|---|---|"]
    for r in rows:
        if r["metric"] in metrics:
            vals = " | ".join(f"{v:.4g}" for v in r["values"])  # type: ignore[union-attr]
            lines.append(f"| {r['table']} | {r['row']} | {r['metric']} | {vals} | {r['mean']:.4g} | {r['sd']:.3g} | {r['range']:.3g} |")
    md.write_text("\n".join(lines) + "\n")
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["table", "row", "metric", *names, "mean", "sd", "range"])
        for r in rows:
            w.writerow([r["table"], r["row"], r["metric"], *r["values"], r["mean"], r["sd"], r["range"]])  # type: ignore[misc]
    return md, csv_path
