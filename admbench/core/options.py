"""Options dataclass fields that carry their own CLI description.

A field made with :func:`option` holds its default and, in its metadata, the help text, the
choices and (when it differs from ``--field-name``) the flag. Library code reads the dataclass;
:func:`admbench.commands.options.click_options` builds the click options from the same fields, so a
default or a help text is written once.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def option(default: Any = dataclasses.MISSING, help: str = "", *, choices: tuple[Any, ...] | None = None,  # noqa: A002
           flag: str | None = None, factory: Any = dataclasses.MISSING, cli: bool = True) -> Any:
    """A dataclass field with CLI metadata (``cli=False``: a library-only field, no flag)."""
    meta: dict[str, Any] = {"help": help, "cli": cli}
    if choices is not None:
        meta["choices"] = tuple(choices)
    if flag is not None:
        meta["flag"] = flag
    if factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)
