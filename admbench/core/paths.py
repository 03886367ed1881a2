"""How a path appears in what admbench writes: relative to the command's working directory.

Reports, tables and their step records are committed and read on other machines, so they must not
hold an absolute path of the machine that made them (``/home/alice/...`` says nothing elsewhere and
leaks a user name).  A path relative to the directory the command ran in reads the same for anyone
who runs the same command from their checkout.

A path given with bytes that are not UTF-8 (``\\xff``) arrives as a string with lone surrogates,
which no UTF-8 writer accepts: :func:`printable` is how such a path is printed or stored as text."""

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


def printable(text: str) -> str:
    """``text`` as the terminal can show it: a path's undecodable bytes (``\\xff`` in an argument,
    held as a lone surrogate) are written back as ``\\xff`` instead of failing the print."""
    try:
        text.encode("utf-8")
        return text
    except UnicodeEncodeError:
        return text.encode("utf-8", "surrogateescape" if _only_escapes(text) else "backslashreplace").decode(
            "utf-8", "backslashreplace")


def _only_escapes(text: str) -> bool:
    """Whether every lone surrogate of ``text`` is one ``surrogateescape`` made from a byte."""
    return all(not 0xD800 <= ord(c) <= 0xDFFF or 0xDC80 <= ord(c) <= 0xDCFF for c in text)
