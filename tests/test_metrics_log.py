"""The per-epoch metrics log survives a kill at any moment.

The log used to be appended in place: a kill mid-write left a torn last line, and the resumed run
then failed on ``json.loads`` before it could train."""

from __future__ import annotations

import json

import pytest

from admbench.errors import AdmbenchError
from admbench.training.metrics_log import MetricsLog


def test_append_rewrites_whole_and_leaves_no_temporary(tmp_path):
    log = MetricsLog(tmp_path, 1)
    log.append({"epoch": 0, "loss": 2.0})
    log.append({"epoch": 1, "loss": 1.5, "val_minFDE": 3.0})
    assert [r["epoch"] for r in log.rows()] == [0, 1]
    assert log.csv.read_text().splitlines()[0] == "epoch,loss,val_minFDE"
    assert not list(tmp_path.glob(".*tmp-*"))


def test_torn_last_line_is_dropped_with_a_note(tmp_path, capsys):
    log = MetricsLog(tmp_path, 1)
    log.jsonl.write_text(json.dumps({"epoch": 0, "loss": 2.0}) + "\n" + '{"epoch": 1, "lo')
    assert log.rows() == [{"epoch": 0, "loss": 2.0}]
    assert "incomplete last line" in capsys.readouterr().err
    log.append({"epoch": 1, "loss": 1.0})  # the resumed run logs its epoch over the torn one
    assert [r["epoch"] for r in log.rows()] == [0, 1]
    assert log.jsonl.read_text().count("\n") == 2


def test_corrupt_line_inside_is_refused_naming_the_file(tmp_path):
    log = MetricsLog(tmp_path, 2)
    log.jsonl.write_text("garbage\n" + json.dumps({"epoch": 0}) + "\n")
    with pytest.raises(AdmbenchError, match="line 1 is not an epoch record") as err:
        log.rows()
    assert "metrics-stage2.jsonl" in str(err.value)
