"""A tiny synthetic Argoverse 1 root and its shards, built in process, for tests of every command.

``cli(*args)`` runs ``admbench ARGS`` in process (click's runner, stderr apart) and returns the
result; ``one_error_line(result)`` checks the one-line error contract and returns that line."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from click.testing import CliRunner, Result

SMALL_MODEL_TOML = "[model]\nhidden = 16\nnum_heads = 2\nnum_temporal_layers = 1\nnum_global_layers = 1\n"


@dataclass(frozen=True)
class Tiny:
    base: Path

    @property
    def root(self) -> Path:
        return self.base / "root"

    @property
    def maps(self) -> Path:
        return self.root / "map_files"

    @property
    def shards(self) -> Path:
        return self.base / "shards"

    @property
    def small_toml(self) -> Path:
        return self.base / "small.toml"

    def val_seq_id(self) -> int:
        from admbench.shards.shardset import ShardSet

        return int(ShardSet.open(self.shards).seq_ids("val")[0])


def build_tiny(base: Path, scenes: int = 12) -> Tiny:
    """Synthesise ``scenes`` scenes (train / val / test_obs) and convert them to Parquet shards."""
    from admbench.convert.convert import ConvertOptions, convert
    from admbench.datasets.synth import write_synthetic_root

    t = Tiny(base)
    write_synthetic_root(t.root, scenes, 4, (0.5, 0.3, 0.2))
    convert([t.root], t.maps, t.shards, ConvertOptions(formats=("parquet",), progress=False))
    t.small_toml.write_text(SMALL_MODEL_TOML)
    return t


def cli(*args: object) -> Result:
    """``admbench ARGS`` in process."""
    from admbench.cli import cli as group

    return CliRunner().invoke(group, [str(a) for a in args])


def one_error_line(res: Result) -> str:
    """The single ``admbench: error: ...`` line of a refused command (exit 2, no traceback)."""
    assert res.exit_code == 2, (res.exit_code, res.output, res.exception)
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("admbench: error: "), res.stderr
    assert "Traceback" not in res.output
    return lines[0]
