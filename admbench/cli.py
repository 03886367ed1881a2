"""The ``admbench`` command line: a click group whose commands are thin wrappers.

Each command lives in ``admbench/commands/<name>.py`` as a click command and calls a library
function; this module holds no logic beyond loading them lazily (so ``admbench --help`` does not
import torch) and turning :class:`~admbench.errors.AdmbenchError` into one line and exit status 2.
A command appears only once its module exists: nothing is listed that is not built.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

import click

from admbench import __version__
from admbench.errors import AdmbenchError

# name -> (module, attribute, one-line help). Order is the order of the data flow.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "synth": ("admbench.commands.synth", "synth", "Write a synthetic city in the exact Argoverse 1 on-disk formats."),
    "maps": ("admbench.commands.maps", "maps", "Inspect and query Argoverse 1 HD maps."),
    "convert": ("admbench.commands.convert", "convert", "Convert Argoverse 1 CSVs + maps to Parquet/MCAP scene shards."),
    "inspect": ("admbench.commands.inspect", "inspect", "Summarise a CSV, split folder, archive or shard directory."),
    "models": ("admbench.commands.models", "models", "List the model zoo with parameter counts."),
    "train": ("admbench.commands.train", "train", "Train stage 1 / stage 2 (or a one-stage baseline)."),
    "eval": ("admbench.commands.eval", "eval_", "Evaluate a checkpoint on a split (official Argoverse metrics)."),
    "table": ("admbench.commands.table", "table", "Produce the paper's tables (Markdown + CSV + PNG)."),
    "submit": ("admbench.commands.submit", "submit", "Write, validate and score leaderboard files (AV1 h5, AV2 Parquet)."),
    "render": ("admbench.commands.render", "render", "Render a scene with predictions to PNG or MCAP."),
    "bench": ("admbench.commands.bench", "bench", "Benchmarks: convert, loader, inference, train."),
    "demo": ("admbench.commands.demo", "demo", "Run the whole pipeline on a synthetic city."),
    "reproduce": ("admbench.commands.reproduce", "reproduce", "Regenerate the reference results on real Argoverse 1 scenes."),
    "spread": ("admbench.commands.spread", "spread", "Run-to-run spread of the tables of several pipeline runs."),
}


def _available() -> list[str]:
    return [name for name, (mod, _, _) in COMMANDS.items() if importlib.util.find_spec(mod) is not None]


class LazyGroup(click.Group):
    """A group that imports a command's module only when that command runs."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return _available()

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS or cmd_name not in _available():
            return None
        module, attr, _ = COMMANDS[cmd_name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="admbench")
def cli() -> None:
    """admbench: from raw Argoverse 1 to the ADM paper's tables."""


def main(argv: list[str] | None = None) -> None:
    """Console entry point: user errors become one line on stderr and exit status 2."""
    try:
        cli.main(args=argv, prog_name="admbench", standalone_mode=False)
    except AdmbenchError as exc:
        click.echo(f"admbench: error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("admbench: aborted", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        click.echo("admbench: interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":  # pragma: no cover
    main()
