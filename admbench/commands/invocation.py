"""The command as the user typed it: recorded beside every result (eval summaries, tables, reports)."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Iterator
from pathlib import Path

import click


def command_line() -> str:
    """The exact command as typed (recorded beside every result). Outside the console script (click's
    test runner, a library caller) the command is rebuilt from the parsed click parameters."""
    entry = Path(sys.argv[0]) if sys.argv else Path()
    if entry.name == "admbench" or (entry.name == "__main__.py" and entry.parent.name == "admbench"):
        return "admbench " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    ctx = click.get_current_context(silent=True)
    if ctx is None:
        return "(library call)"
    words = ["admbench", *ctx.command_path.split()[1:]]
    for chain in reversed(list(_contexts(ctx))):
        for param in chain.command.params:
            value = chain.params.get(param.name)
            if value is None or value is False or value == () or not isinstance(param, click.Option | click.Argument):
                continue
            if isinstance(param, click.Argument):
                words.append(str(value))
                continue
            flag = param.opts[0]
            for v in value if isinstance(value, tuple) else (value,):
                words += [flag] if v is True else [flag, str(v)]
    return " ".join(shlex.quote(w) for w in words)


def _contexts(ctx: click.Context | None) -> Iterator[click.Context]:
    while ctx is not None:
        yield ctx
        ctx = ctx.parent
