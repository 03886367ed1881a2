"""``submit validate FILE.parquet --shards DIR --split test``: an Argoverse 2 submission checked for
coverage against the converted test split (a file missing a scenario fails without --annotations)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from click.testing import CliRunner

from admbench.cli import cli
from admbench.convert.convert import ConvertOptions, convert
from admbench.submission.argoverse2_parquet import write_submission_parquet
from tests.av2_support import real_av2_root


def test_validate_against_test_shards(tmp_path: Path) -> None:
    root = real_av2_root()
    convert([root], None, tmp_path / "shards", ConvertOptions(dataset="av2", progress=False, splits=("test", "val")))
    runner = CliRunner()
    sub = tmp_path / "sub.parquet"
    wrote = runner.invoke(cli, ["submit", "--checkpoint", "cv", "--shards", str(tmp_path / "shards"), "--split",
                                "test", "--out", str(sub), "--device", "cpu"])
    assert wrote.exit_code == 0, wrote.output
    ok = runner.invoke(cli, ["submit", "validate", str(sub), "--shards", str(tmp_path / "shards"), "--split", "test"])
    assert ok.exit_code == 0, ok.output
    assert "all 1 scenarios of split 'test'" in ok.output
    (test_id,) = [p.name for p in (root / "test").iterdir()]
    other = tmp_path / "other.parquet"
    rng = np.random.default_rng(0)
    write_submission_parquet({"0a0af725-0000-0000-0000-000000000000": {"1": (rng.normal(size=(6, 60, 2)),
                                                                            np.arange(1, 7) / 21)}}, other)
    bad = runner.invoke(cli, ["submit", "validate", str(other), "--shards", str(tmp_path / "shards"),
                              "--split", "test"])
    assert bad.exit_code == 1 and "1 expected scenarios missing: " + test_id in bad.output
    assert "unexpected scenarios (not among those expected)" in bad.output, bad.output
    unchecked = runner.invoke(cli, ["submit", "validate", str(other)])
    assert unchecked.exit_code == 0 and "give --shards DIR --split test" in unchecked.output
    both = runner.invoke(cli, ["submit", "validate", str(sub), "--shards", str(tmp_path), "--annotations", str(sub)])
    assert both.exit_code == 2 and "not both" in both.output
