"""``admbench bench NAME``: a group over :mod:`admbench.bench`'s benchmark modules (lazy imports)."""

from __future__ import annotations

import importlib
import importlib.util

import click

from admbench.bench import BENCHMARKS
from admbench.commands.suggest import SuggestingGroup


class _BenchGroup(SuggestingGroup):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return [n for n, m in BENCHMARKS.items() if importlib.util.find_spec(m) is not None]

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in self.list_commands(ctx):
            return None
        return importlib.import_module(BENCHMARKS[cmd_name]).command


@click.group(cls=_BenchGroup)
def bench() -> None:
    """Throughput and latency benchmarks, each beside a baseline measured in the same run."""
