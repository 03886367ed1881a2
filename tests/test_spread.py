"""``admbench spread``: rows matched across runs, mean and range per metric, bad folders named."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from click.testing import CliRunner

from admbench.cli import cli
from admbench.errors import AdmbenchError
from admbench.reports.spread import TABLE_KEYS, seed_spread

PAPER = "ADM paper (published)"


def _run(folder: Path, fde: dict[str, float]) -> Path:
    tables = folder / "tables"
    tables.mkdir(parents=True)
    for table, (keys, metrics) in TABLE_KEYS.items():
        cols = ["source", *keys, *metrics]
        with open(tables / f"{table}.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, cols)
            w.writeheader()
            for method, value in fde.items():
                row = {k: method if k in ("method", "estimator") else "6" for k in keys}
                w.writerow({"source": "admbench (measured)", **row, **{m: value for m in metrics}})
                w.writerow({"source": PAPER, **row, **{m: 0.0 for m in metrics}})  # never compared
    return folder


def test_spread_matches_rows_and_reports_mean_and_range(tmp_path: Path) -> None:
    a = _run(tmp_path / "seed-a", {"ADM": 4.0, "HiVT": 5.0, "only-a": 1.0})
    b = _run(tmp_path / "seed-b", {"ADM": 4.5, "HiVT": 4.0})
    rows = seed_spread([a, b])
    adm = [r for r in rows if r["table"] == "accuracy" and r["row"] == "ADM" and r["metric"] == "minFDE"]
    assert len(adm) == 1 and adm[0]["values"] == [4.0, 4.5]
    assert adm[0]["mean"] == pytest.approx(4.25) and adm[0]["range"] == pytest.approx(0.5)
    assert adm[0]["sd"] == pytest.approx(0.5 / 2**0.5)  # sample sd of two values: |a - b| / sqrt(2)
    assert not any(r["row"].startswith("only-a") for r in rows)  # not in every run: not compared
    res = CliRunner().invoke(cli, ["spread", str(a), str(b), "--out", str(tmp_path / "spread")])
    assert res.exit_code == 0, res.output
    md = (tmp_path / "spread.md").read_text()
    assert "| accuracy | ADM | minFDE | 4 | 4.5 | 4.25 | 0.354 | 0.5 |" in md
    assert (tmp_path / "spread.csv").read_text().count("\n") == len(rows) + 1


def test_spread_names_a_folder_without_tables(tmp_path: Path) -> None:
    a = _run(tmp_path / "a", {"ADM": 4.0})
    (tmp_path / "empty").mkdir()
    with pytest.raises(AdmbenchError, match="no accuracy table"):
        seed_spread([a, tmp_path / "empty"])
    b = _run(tmp_path / "b", {"ADM": 4.5})
    (b / "tables" / "fast-samplers.csv").unlink()  # a folder from before the fast-samplers table
    tables = {r["table"] for r in seed_spread([a, b])}
    assert "fast-samplers" not in tables and "accuracy" in tables
    with pytest.raises(AdmbenchError, match="at least two"):
        seed_spread([a])
