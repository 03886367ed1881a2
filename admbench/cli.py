"""The ``admbench`` command line: a click group whose commands are thin wrappers.

Each command lives in ``admbench/commands/<name>.py`` as a click command and calls a library
function; this module holds no logic beyond loading them lazily (so ``admbench --help`` does not
import torch) and keeping the exit-status contract every command's help relies on:

- 0: the command did what it was asked;
- 1: a check ran and found problems (``submit validate``, ``inspect --verify`` ...: the command calls
  ``ctx.exit(1)`` after printing them);
- 2: a usage error (click's own) or bad input, i.e. an :class:`~admbench.errors.AdmbenchError`,
  printed as one line on stderr, never a traceback;
- 130: interrupted (Ctrl-C).

Click runs in standalone mode so that its own exit codes (``ctx.exit(n)``, usage errors) reach the
process; the group turns AdmbenchError and Ctrl-C into click exits, so the contract also holds
under click's ``CliRunner``. A command appears only once its module exists: nothing is listed
that is not built.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

import click

from admbench import __version__
from admbench.commands.suggest import SuggestingGroup
from admbench.core.paths import ESCAPE_ERRORS, printable
from admbench.errors import AdmbenchError

# name -> (module, attribute, one-line help). Order is the order of the data flow.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "synth": ("admbench.commands.synth", "synth", "Write a synthetic city in the exact Argoverse 1 or 2 on-disk formats."),
    "maps": ("admbench.commands.maps", "maps", "Inspect and query Argoverse 1 HD maps (AV2 maps come with each scenario)."),
    "convert": ("admbench.commands.convert", "convert", "Convert Argoverse 1 or 2 scenarios + maps to Parquet/MCAP scene shards."),
    "inspect": ("admbench.commands.inspect", "inspect", "Summarise raw Argoverse 1 or 2 data, or a shard directory."),
    "models": ("admbench.commands.models", "models", "List the model zoo with parameter counts."),
    "train": ("admbench.commands.train", "train", "Train stage 1 / stage 2 (or a one-stage baseline)."),
    "eval": ("admbench.commands.eval", "eval_", "Evaluate a checkpoint on a split (the official metrics of its dataset, AV1 or AV2)."),
    "table": ("admbench.commands.table", "table", "Produce the paper's tables (Markdown + CSV + PNG)."),
    "submit": ("admbench.commands.submit", "submit", "Write, validate and score leaderboard files (AV1 h5, AV2 Parquet)."),
    "render": ("admbench.commands.render", "render", "Render a scene with predictions to PNG or MCAP."),
    "bench": ("admbench.commands.bench", "bench", "Benchmarks: synth, convert, loader, inference, train, samplers, eval, gpu; all of them."),
    "demo": ("admbench.commands.demo", "demo", "Run the whole pipeline on a synthetic city."),
    "reproduce": ("admbench.commands.reproduce", "reproduce", "Regenerate the reference results on real Argoverse 1 scenes."),
    "spread": ("admbench.commands.spread", "spread", "Run-to-run spread of the tables of several pipeline runs."),
}


def _available() -> list[str]:
    return [name for name, (mod, _, _) in COMMANDS.items() if importlib.util.find_spec(mod) is not None]


class LazyGroup(SuggestingGroup):
    """A group that imports a command's module only when that command runs."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return _available()

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS or cmd_name not in _available():
            return None
        module, attr, _ = COMMANDS[cmd_name]
        return getattr(importlib.import_module(module), attr)

    def invoke(self, ctx: click.Context) -> object:
        """Run the subcommand; a user error becomes one stderr line and exit 2, Ctrl-C exit 130."""
        try:
            return super().invoke(ctx)
        except AdmbenchError as exc:
            click.echo(printable(f"admbench: error: {exc}"), err=True)
            raise click.exceptions.Exit(2) from None
        except OSError as exc:  # a safety net: the writers report their OS errors as AdmbenchError
            if exc.filename is None:
                raise
            where = os.fsdecode(exc.filename)
            click.echo(printable(f"admbench: error: {where}: {exc.strerror or exc}"), err=True)
            raise click.exceptions.Exit(2) from None
        except KeyboardInterrupt:
            click.echo("admbench: interrupted", err=True)
            raise click.exceptions.Exit(130) from None

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="admbench")
def cli() -> None:
    """admbench: from raw Argoverse 1 or Argoverse 2 motion-forecasting data to the ADM paper's tables."""


def main(argv: list[str] | None = None) -> None:
    """Console entry point: exits with the status of the command (see the module docstring).

    Click's standalone mode calls ``sys.exit`` itself; before, ``standalone_mode=False`` returned the
    code of ``ctx.exit(1)`` and this function dropped it, so failed checks exited 0. A terminal whose
    encoding is strict gets the bytes of a non-UTF-8 path escaped (``\\xff``) instead of an
    encoding error in the middle of the output."""
    for stream in (sys.stdout, sys.stderr):
        if getattr(stream, "errors", None) == "strict" and hasattr(stream, "reconfigure"):
            stream.reconfigure(errors=ESCAPE_ERRORS)
    cli.main(args=argv, prog_name="admbench")


if __name__ == "__main__":  # pragma: no cover
    main()
