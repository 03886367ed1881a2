"""The one exception type a user can cause.

Everything a user can get wrong (a bad path, a malformed CSV, a missing map city, a wrong
checkpoint, a corrupt shard) is raised as :class:`AdmbenchError` with a message that names the
file and the problem.  The CLI turns it into one line on stderr and exit status 2, never a
traceback; library callers can catch it like any other exception.
"""

from __future__ import annotations

from pathlib import Path


class AdmbenchError(Exception):
    """A problem with the user's input, reported as one clear line."""

    def __init__(self, message: str, path: str | Path | None = None) -> None:
        self.path = None if path is None else str(path)
        super().__init__(f"{self.path}: {message}" if self.path else message)


class OptionError(AdmbenchError):
    """A bad value for one option. ``option`` is the field name in its options dataclass (the
    library's name for it); the CLI reports the flag instead (``shard_size`` -> ``--shard-size``)."""

    def __init__(self, option: str, problem: str, path: str | Path | None = None) -> None:
        self.option, self.problem = option, problem
        super().__init__(f"{option} {problem}", path)
