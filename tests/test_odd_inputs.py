"""Hints and odd inputs: each gets one precise line (exit 2) or the documented success.

The resume hint of an unfinished conversion is the exact command that resumes it; paths with bytes
that are not UTF-8 are printed escaped; absurd training settings and model sizes are refused before
any step; a map of another place is refused by eval instead of scoring DAC against it; odd files
where a scenario's files belong, JSON nested past the parser's limit, random .npy bytes and a
missing submission each get one line; a failed first conversion does not claim its --out."""

from __future__ import annotations

import os
import shlex
import shutil
from pathlib import Path

import pytest

from tests.helpers.tiny import Tiny, cli, one_error_line

DEEP = "[" * 200_000 + "]" * 200_000


@pytest.fixture(scope="module")
def tiny(tiny_site: Tiny) -> Tiny:
    """The conftest's tiny site (read only here: every output goes to the test's own folder)."""
    return tiny_site


@pytest.fixture(scope="module")
def av2_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from admbench.datasets.synth import write_synthetic_root

    root = tmp_path_factory.mktemp("av2") / "root"
    write_synthetic_root(root, 8, 1, (0.5, 0.25, 0.25), fmt="av2")
    return root


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    return dst


def _first_csv(root: Path, split: str = "val") -> Path:
    return sorted((root / split / "data").glob("*.csv"))[0]


def _hint(shards: Path) -> list[str]:
    """The command inside the resume hint that eval prints for an unfinished folder."""
    line = one_error_line(cli("eval", "--checkpoint", "cv", "--shards", shards))
    assert "resume it by running the same command again: `" in line and "(with the options" not in line, line
    return shlex.split(line.split("`")[1])


# --- the resume hint ------------------------------------------------------------------------------------


def test_the_av1_resume_hint_is_the_command_that_resumes(tiny: Tiny, tmp_path: Path) -> None:
    root = _copy(tiny.root, tmp_path / "with space")
    bad = _first_csv(root)
    good = bad.read_bytes()
    bad.write_text("not,a,scenario\n")
    out = tmp_path / "shards"
    flags = ["--shard-size", "3", "--format", "parquet", "--no-mcap-viz", "--split", "train,val"]
    one_error_line(cli("convert", "--root", root, "--maps", tiny.maps, "--out", out, *flags))
    words = _hint(out)
    assert words[:2] == ["admbench", "convert"] and words[words.index("--root") + 1] == str(root.resolve())
    for flag, value in (("--shard-size", "3"), ("--format", "parquet"), ("--split", "train,val")):
        assert flag in words and words[words.index(flag) + 1] == value, words
    assert "--no-mcap-viz" in words and "--maps" in words and "--overwrite" not in words
    bad.write_bytes(good)
    res = cli(*words[1:])  # exactly the hint, repaired input: it resumes (no "different options")
    assert res.exit_code == 0, res.output
    from admbench.shards.shardset import ShardSet

    assert ShardSet.open(out).manifest["options"]["shard_size"] == 3


def test_the_av2_resume_hint_names_the_dataset_and_no_maps(av2_root: Path, tmp_path: Path) -> None:
    root = _copy(av2_root, tmp_path / "root")
    scenario = sorted((root / "val").iterdir())[0]
    parquet = next(scenario.glob("scenario_*.parquet"))
    good = parquet.read_bytes()
    parquet.write_bytes(b"PAR1 not really")
    out = tmp_path / "shards"
    one_error_line(cli("convert", "--dataset", "av2", "--root", root, "--out", out, "--on-error", "fail",
                       "--shard-size", "2"))
    words = _hint(out)
    assert "--maps" not in words and "None" not in words, words
    assert words[words.index("--dataset") + 1] == "av2" and words[words.index("--shard-size") + 1] == "2"
    parquet.write_bytes(good)
    res = cli(*words[1:])
    assert res.exit_code == 0, res.output


def test_a_failed_first_conversion_does_not_claim_its_out(tiny: Tiny, tmp_path: Path) -> None:
    broken = _copy(tiny.root, tmp_path / "broken")
    _first_csv(broken, "train").write_text("garbage\n")  # the first shard: none finishes
    out = tmp_path / "shards"
    one_error_line(cli("convert", "--root", broken, "--maps", tiny.maps, "--out", out))
    assert (out / ".convert" / "run.json").is_file()
    res = cli("convert", "--root", tiny.root, "--maps", tiny.maps, "--out", out, "--shard-size", 5)
    assert res.exit_code == 0, res.output  # other inputs and options, nothing finished: accepted
    from admbench.shards.shardset import ShardSet

    shardset = ShardSet.open(out)
    assert shardset.manifest["inputs"]["roots"] == [str(tiny.root.resolve())]


def test_a_conversion_that_finished_shards_still_claims_its_out(tiny: Tiny, tmp_path: Path) -> None:
    out = tmp_path / "shards"
    assert cli("convert", "--root", tiny.root, "--maps", tiny.maps, "--out", out, "--format", "parquet").exit_code == 0
    line = one_error_line(cli("convert", "--root", tiny.root, "--maps", tiny.maps, "--out", out, "--shard-size", 5))
    assert "different options" in line and "shard_size" in line, line


# --- paths that are not UTF-8 ---------------------------------------------------------------------------


def test_a_non_utf8_byte_in_root_converts_and_in_out_is_one_line(tiny: Tiny, tmp_path: Path) -> None:
    odd_root = Path(os.fsdecode(bytes(tmp_path) + b"/r\xff"))
    shutil.copytree(tiny.root, odd_root)
    res = cli("convert", "--root", odd_root, "--maps", tiny.maps, "--out", tmp_path / "shards", "--format",
              "parquet,mcap")
    assert res.exit_code == 0, res.output
    odd_out = Path(os.fsdecode(bytes(tmp_path) + b"/s\xff"))
    line = one_error_line(cli("convert", "--root", tiny.root, "--maps", tiny.maps, "--out", odd_out))
    assert "s\\xff" in line and "not UTF-8" in line, line
    assert not os.path.lexists(odd_out)
    for args in (["eval", "--checkpoint", "cv", "--shards", tiny.shards, "--out", odd_out],
                 ["synth", "--out", odd_out, "--scenes", 2]):
        assert "s\\xff" in one_error_line(cli(*args))


def test_a_non_utf8_path_in_the_output_of_a_strict_terminal(tiny: Tiny, tmp_path: Path) -> None:
    """The entry point on a terminal whose encoding is strict UTF-8: the summary that records the
    command (with a ``\\xff`` map path) is printed, escaped, not cut by an encoding error."""
    import subprocess

    from tests.helpers.cli import entry_point

    maps = Path(os.fsdecode(bytes(tmp_path) + b"/m\xff"))
    shutil.copytree(tiny.maps, maps)
    env = {**os.environ, "PYTHONIOENCODING": "utf-8:strict", "OMP_NUM_THREADS": "1",
           "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.run([*entry_point(), "eval", "--checkpoint", "cv", "--shards", str(tiny.shards), "--maps",
                           maps], capture_output=True, env=env, timeout=300)
    assert proc.returncode == 0 and b"m\\xff" in proc.stdout and b"Traceback" not in proc.stderr, proc.stderr


def test_a_missing_non_utf8_root_is_one_printable_line(tiny: Tiny, tmp_path: Path) -> None:
    line = one_error_line(cli("convert", "--root", os.fsdecode(b"/nowhere/\xff"), "--maps", tiny.maps,
                              "--out", tmp_path / "s"))
    assert line == "admbench: error: /nowhere/\\xff: no such file or directory", line


# --- absurd training settings and model sizes -----------------------------------------------------------


@pytest.mark.parametrize(("flag", "value"), [("--lr", "nan"), ("--lr", "inf"), ("--lr", "-inf"),
                                           ("--weight-decay", "nan")])
def test_train_refuses_a_learning_rate_that_is_not_finite(tiny: Tiny, tmp_path: Path, flag: str, value: str
                                                          ) -> None:
    line = one_error_line(cli("train", "--shards", tiny.shards, "--out", tmp_path / "run", "--model", "hivt",
                              "--config", tiny.small_toml, "--max-steps", 1, flag, value))
    assert f"train.{flag[2:].replace('-', '_')} must be a finite number" in line, line
    assert not (tmp_path / "run" / "stage1.pt").exists()


def test_train_refuses_a_width_its_heads_do_not_divide(tiny: Tiny, tmp_path: Path) -> None:
    toml = tmp_path / "bad.toml"
    toml.write_text("[model]\nhidden = 15\nnum_heads = 2\n")
    line = one_error_line(cli("train", "--shards", tiny.shards, "--out", tmp_path / "run", "--model", "hivt",
                              "--config", toml, "--max-steps", 1))
    assert "hidden = 15 is not divisible by num_heads = 2" in line, line


@pytest.mark.parametrize("bad", [{"hidden": 0}, {"num_heads": -1}, {"dropout": 1.5}, {"trajectory_scale": float("inf")},
                                 {"hidden": 16, "num_heads": 2, "denoiser_heads": 3}])
def test_model_configs_are_checked_before_building(bad: dict) -> None:
    from admbench.errors import AdmbenchError
    from admbench.models.zoo import build_model

    with pytest.raises(AdmbenchError, match="model adm: "):
        build_model("adm", bad)


# --- a map of another place -----------------------------------------------------------------------------


def test_eval_refuses_a_map_that_does_not_cover_the_scenes(tiny: Tiny, real_maps: Path) -> None:
    """The synthetic city's scenes against the real Argoverse 1 maps: same city names, other streets."""
    line = one_error_line(cli("eval", "--checkpoint", "cv", "--shards", tiny.shards, "--maps", real_maps))
    assert "the map does not" in line and str(real_maps) in line, line
    assert cli("eval", "--checkpoint", "cv", "--shards", tiny.shards, "--maps", tiny.maps).exit_code == 0


def test_submit_score_refuses_a_map_that_does_not_cover_the_scenes(tiny: Tiny, real_maps: Path, tmp_path: Path
                                                                   ) -> None:
    h5 = tmp_path / "val.h5"
    assert cli("submit", "--checkpoint", "cv", "--shards", tiny.shards, "--split", "val", "--out", h5).exit_code == 0
    line = one_error_line(cli("submit", "score", h5, "--shards", tiny.shards, "--split", "val", "--maps", real_maps))
    assert "the map does not" in line, line
    res = cli("submit", "score", h5, "--shards", tiny.shards, "--split", "val", "--maps", tiny.maps)
    assert res.exit_code == 0 and "DAC" in res.stdout, res.output


def test_eval_refuses_the_other_citys_map(real_root: Path, real_maps: Path, tmp_path: Path) -> None:
    """Real scenes with the two cities' map files swapped (PIT's files under MIA's names and back)."""
    swapped = tmp_path / "swapped"
    swapped.mkdir()
    for f in real_maps.iterdir():
        name = f.name.replace("PIT_10314", "@").replace("MIA_10316", "PIT_10314").replace("@", "MIA_10316")
        (swapped / name).symlink_to(f)
    root = tmp_path / "root"
    (root / "val").mkdir(parents=True)
    (root / "val" / "data").symlink_to(real_root / "forecasting_sample" / "data")
    assert cli("convert", "--root", root, "--maps", real_maps, "--out", tmp_path / "s", "--format",
               "parquet").exit_code == 0
    res = cli("eval", "--checkpoint", "cv", "--shards", tmp_path / "s", "--maps", real_maps)
    assert res.exit_code == 0 and "DAC" in res.stdout, res.output
    line = one_error_line(cli("eval", "--checkpoint", "cv", "--shards", tmp_path / "s", "--maps", swapped))
    assert "does not cover" in line or "does not match" in line, line


# --- odd files where a scenario's files belong ----------------------------------------------------------


@pytest.mark.parametrize("kind", ["folder", "fifo"])
@pytest.mark.parametrize("which", ["scenario_*.parquet", "log_map_archive_*.json"])
def test_an_av2_scenario_file_that_is_not_a_file(av2_root: Path, tmp_path: Path, kind: str, which: str) -> None:
    root = _copy(av2_root, tmp_path / "root")
    target = next(sorted((root / "val").iterdir())[0].glob(which))
    target.unlink()
    target.mkdir() if kind == "folder" else os.mkfifo(target)
    line = one_error_line(cli("convert", "--dataset", "av2", "--root", root, "--out", tmp_path / "s"))
    what = "a folder" if kind == "folder" else "a FIFO (named pipe)"
    assert f"{target}: is {what}, not a regular file" in line and "ids do not match" not in line, line


@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_an_av1_csv_that_is_not_a_file(tiny: Tiny, tmp_path: Path, kind: str) -> None:
    root = _copy(tiny.root, tmp_path / "root")
    odd = root / "val" / "data" / "99999.csv"
    odd.mkdir() if kind == "folder" else os.mkfifo(odd)
    line = one_error_line(cli("convert", "--root", root, "--maps", tiny.maps, "--out", tmp_path / "s"))
    assert f"{odd}: not a regular file" in line, line


# --- JSON nested past the parser's limit ----------------------------------------------------------------


def test_a_deeply_nested_manifest_is_one_line(tiny: Tiny, tmp_path: Path) -> None:
    shards = _copy(tiny.shards, tmp_path / "shards")
    (shards / "manifest.json").write_text(DEEP)
    line = one_error_line(cli("eval", "--checkpoint", "cv", "--shards", shards))
    assert f"{shards / 'manifest.json'}: nested too deeply" in line, line


def test_a_deeply_nested_map_table_is_one_line(tiny: Tiny, tmp_path: Path) -> None:
    maps = _copy(tiny.maps, tmp_path / "maps")
    table = sorted(maps.glob("*_tableidx_to_laneid_map.json"))[0]
    table.write_text(DEEP)
    line = one_error_line(cli("eval", "--checkpoint", "cv", "--shards", tiny.shards, "--maps", maps))
    assert f"{table}: nested too deeply" in line, line


def test_a_deeply_nested_av2_map_is_one_line(av2_root: Path, tmp_path: Path) -> None:
    root = _copy(av2_root, tmp_path / "root")
    archive = next(sorted((root / "val").iterdir())[0].glob("log_map_archive_*.json"))
    archive.write_text(DEEP)
    line = one_error_line(cli("convert", "--dataset", "av2", "--root", root, "--out", tmp_path / "s"))
    assert f"{archive}: nested too deeply" in line, line


def test_a_deeply_nested_train_config_is_one_line(tiny: Tiny, tmp_path: Path) -> None:
    toml = tmp_path / "deep.toml"
    toml.write_text("[train]\nlr = " + DEEP + "\n")
    line = one_error_line(cli("train", "--shards", tiny.shards, "--out", tmp_path / "run", "--config", toml))
    assert f"{toml}: nested too deeply" in line, line


# --- random .npy bytes ----------------------------------------------------------------------------------


@pytest.mark.parametrize("content", ["random", "objects"])
def test_random_npy_bytes_are_one_line_without_unpickling_advice(tiny: Tiny, tmp_path: Path, content: str) -> None:
    import numpy as np

    maps = _copy(tiny.maps, tmp_path / "maps")
    raster = sorted(maps.glob("*_driveable_area_mat_*.npy"))[0]
    if content == "random":
        raster.write_bytes(np.random.default_rng(0).bytes(4096))
    else:
        np.save(raster, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    line = one_error_line(cli("eval", "--checkpoint", "cv", "--shards", tiny.shards, "--maps", maps))
    assert str(raster) in line and "pickle" not in line.lower(), line


# --- a missing submission -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["none.h5", "none.parquet"])
@pytest.mark.parametrize("verb", ["validate", "score"])
def test_a_missing_submission_is_exit_2_in_either_format(tiny: Tiny, tmp_path: Path, name: str, verb: str) -> None:
    line = one_error_line(cli("submit", verb, tmp_path / name))
    assert line == f"admbench: error: {tmp_path / name}: no such file", line
