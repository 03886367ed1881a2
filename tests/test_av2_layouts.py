"""Argoverse 2 folders as users hold them: a plain folder of scenario folders (``--split NAME``, test
inferred from the absence of futures), the hint when ``--dataset av2`` is missing, and one scenario
in two splits refused."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from admbench.cli import cli
from admbench.convert.convert import ConvertOptions, convert
from admbench.errors import AdmbenchError
from tests.av2_support import real_av2_root

AV2 = ConvertOptions(dataset="av2", progress=False)


def _plain(tmp_path: Path, split: str) -> Path:
    """The real ``split`` scenario folder(s) copied into a plain folder (no split folder above them)."""
    folder = tmp_path / f"plain-{split}"
    for sub in (real_av2_root() / split).iterdir():
        shutil.copytree(sub, folder / sub.name)
    return folder


def test_plain_folder_with_split(tmp_path: Path) -> None:
    folder = _plain(tmp_path, "val")
    manifest = convert([folder], None, tmp_path / "out", ConvertOptions(**{**AV2.__dict__, "splits": ("val",)}))
    assert {s: v["num_scenes"] for s, v in manifest["splits"].items()} == {"val": 1}


def test_plain_folder_infers_test_without_futures(tmp_path: Path) -> None:
    manifest = convert([_plain(tmp_path, "test")], None, tmp_path / "out", AV2)
    assert {s: v["num_scenes"] for s, v in manifest["splits"].items()} == {"test": 1}


def test_plain_folder_with_futures_needs_split(tmp_path: Path) -> None:
    folder = _plain(tmp_path, "train")
    with pytest.raises(AdmbenchError, match="name its split with --split") as err:
        convert([folder], None, tmp_path / "out", AV2)
    assert str(err.value).startswith(str(folder))
    with pytest.raises(AdmbenchError, match="one split; --split names 2"):
        convert([folder], None, tmp_path / "o2", ConvertOptions(**{**AV2.__dict__, "splits": ("train", "val")}))


def test_neither_layout(tmp_path: Path) -> None:
    (tmp_path / "empty" / "notes").mkdir(parents=True)
    with pytest.raises(AdmbenchError, match=r"no argoverse2 split found: expected <root>/<split>/<scenario_id>/.*"
                                            r"--split NAME"):
        convert([tmp_path / "empty"], None, tmp_path / "out", AV2)


@pytest.mark.parametrize("where", ["root", "plain", "split-folder"])
def test_av2_without_dataset_flag_says_so(tmp_path: Path, where: str) -> None:
    root = real_av2_root()
    target = {"root": root, "plain": _plain(tmp_path, "val"), "split-folder": root / "val"}[where]
    for args in (["convert", "--root", str(target), "--out", str(tmp_path / "o")],
                 ["convert", "--root", str(target), "--maps", str(tmp_path), "--out", str(tmp_path / "o")]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 2, result.output
        assert "this looks like Argoverse 2 (scenario_<id>.parquet folders); add --dataset av2" in result.output
        assert "Traceback" not in result.output


def test_same_scenario_in_two_splits(tmp_path: Path) -> None:
    root = real_av2_root()
    copy = tmp_path / "av2"
    shutil.copytree(root / "train", copy / "train")
    shutil.copytree(root / "train", copy / "val")
    with pytest.raises(AdmbenchError, match="is in two splits") as err:
        convert([copy], None, tmp_path / "out", AV2)
    text = str(err.value)
    assert str(copy / "train") in text and str(copy / "val") in text


def test_help_names_both_datasets() -> None:
    runner = CliRunner()
    top = runner.invoke(cli, ["--help"]).output
    assert "Argoverse 2" in top and "Argoverse 1 or 2" in top
    ev = runner.invoke(cli, ["eval", "--help"]).output
    assert "Argoverse 1 metrics" not in ev and "Argoverse 2" in ev
    val = runner.invoke(cli, ["submit", "validate", "--help"]).output
    assert "Argoverse 2" in val and "--shards" in val
