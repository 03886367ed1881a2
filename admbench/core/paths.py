"""How a path appears in what admbench writes: relative to the command's working directory.

Reports, tables and their step records are committed and read on other machines, so they must not
hold an absolute path of the machine that made them (``/home/alice/...`` says nothing elsewhere and
leaks a user name).  A path relative to the directory the command ran in reads the same for anyone
who runs the same command from their checkout.

A path given with bytes that are not UTF-8 (``\\xff``) arrives as a string with lone surrogates,
which no UTF-8 writer accepts: :func:`printable` is how such a path is printed or stored as text."""

from __future__ import annotations

import codecs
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


ESCAPE_ERRORS = "admbench-escape"  # codec error handler: an undecodable path byte as ``\\xNN``


def _escape(exc: UnicodeError) -> tuple[str, int]:
    """``\\xNN`` for each byte that ``surrogateescape`` carried in, ``\\uNNNN`` for other lone surrogates."""
    if not isinstance(exc, UnicodeEncodeError):
        raise exc
    text = exc.object[exc.start:exc.end]
    return "".join(f"\\x{ord(c) - 0xDC00:02x}" if 0xDC80 <= ord(c) <= 0xDCFF else f"\\u{ord(c):04x}"
                   for c in text), exc.end


codecs.register_error(ESCAPE_ERRORS, _escape)


def printable(text: str) -> str:
    """``text`` as a UTF-8 writer accepts it: a path's undecodable bytes (``\\xff`` in an argument,
    held as a lone surrogate) are written back as ``\\xff`` instead of failing the write."""
    return text.encode("utf-8", ESCAPE_ERRORS).decode("utf-8")
