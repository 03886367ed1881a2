"""How a path appears in what admbench writes: relative to the command's working directory.

Reports, tables and their step records are committed and read on other machines, so they must not
hold an absolute path of the machine that made them (``/home/alice/...`` says nothing elsewhere and
leaks a user name).  A path relative to the directory the command ran in reads the same for anyone
who runs the same command from their checkout."""

from __future__ import annotations

import os
import re
from pathlib import Path


def shown_path(path: str | Path, cwd: str | Path | None = None) -> str:
    """``path`` relative to ``cwd`` (default: the current working directory), in POSIX form."""
    base = Path(cwd) if cwd is not None else Path.cwd()
    return Path(os.path.relpath(Path(path).absolute(), base.absolute())).as_posix()


def _shown_word(word: str, cwd: str | Path | None) -> str:
    opt, eq, value = word.partition("=") if "=" in word and not os.path.isabs(word) else ("", "", word)
    return f"{opt}{eq}{shown_path(value, cwd)}" if os.path.isabs(value) else word


def shown_command(command: str, cwd: str | Path | None = None) -> str:
    """A recorded command line with its absolute-path words made relative (``--out=/x``, ``ADM=/x`` too).

    Words are rewritten in place (whitespace and any other text kept as they are), so a command
    line stays the one typed, only runnable from the same working directory on any machine."""
    return "".join(_shown_word(w, cwd) for w in re.split(r"(\s+)", command))
