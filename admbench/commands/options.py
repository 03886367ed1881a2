"""Click options built from options dataclasses, so a default, a help text or a choice is written
once, on the dataclass field (:func:`admbench.core.options.option`).

- :func:`click_options` turns fields into ``--field-name`` options (bools become ``--x/--no-x``,
  tuples a comma-separated list, ``choices`` a :class:`click.Choice`);
- :func:`pop_options` builds the dataclass back from the command's keyword arguments;
- :func:`flags_for_options` rewrites a library :class:`~admbench.errors.OptionError`, which names the
  field, into the same one-line error naming the flag the user typed.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import click

from admbench.errors import AdmbenchError, OptionError

_SCALARS = {int: int, float: float, str: str}


def flag_of(f: dataclasses.Field) -> str:
    """The field's command-line flag: its metadata's ``flag``, else ``--field-name``."""
    return f.metadata.get("flag") or "--" + f.name.replace("_", "-")


def _base(hint: Any) -> tuple[Any, bool]:
    """``(the non-None type of a hint, whether None is allowed)``."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0], True
    return hint, False


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return None


def _csv(value: Any) -> tuple[str, ...] | None:
    if value is None or isinstance(value, tuple):
        return value
    return tuple(v.strip() for v in str(value).split(",") if v.strip())


def _click_option(f: dataclasses.Field, hint: Any, layered: bool) -> Callable[[Callable], Callable]:
    typ, _ = _base(hint)
    default = _default(f)
    help_text = f.metadata.get("help", "")
    flag = flag_of(f)
    kw: dict[str, Any] = {"help": help_text}
    if layered:  # the command fills defaults itself (e.g. train: defaults < config file < flags)
        kw["default"] = None
        if default is not None and default != () and default is not False:
            shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
            kw["help"] = f"{help_text} (default {shown})".strip()
    else:
        kw["default"] = default
        kw["show_default"] = default is not None and default is not False
    if typ is bool:
        if default is False and not layered:  # a plain switch
            return click.option(flag, f.name, is_flag=True, default=False, help=kw["help"])
        return click.option(f"{flag}/--no-{flag[2:]}", f.name, **kw)
    if typing.get_origin(typ) is tuple:
        if not layered and default is not None:
            kw["default"] = ",".join(map(str, default))
        kw["callback"] = lambda _ctx, _param, value: _csv(value)
        return click.option(flag, f.name, type=str, **kw)
    if "choices" in f.metadata:
        return click.option(flag, f.name, type=click.Choice(list(f.metadata["choices"])), **kw)
    return click.option(flag, f.name, type=_SCALARS.get(typ, str), **kw)


def click_options(cls: type, names: Sequence[str] | None = None, *, layered: bool = False
                  ) -> Callable[[Callable], Callable]:
    """Decorator adding a click option per field of ``cls`` (``names``: these fields, in this order;
    default: every field with CLI metadata). ``layered``: options default to None and the help
    states the dataclass default (for commands that merge flags over other sources)."""
    hints = typing.get_type_hints(cls)
    by_name = {f.name: f for f in dataclasses.fields(cls)}
    wanted = list(names) if names is not None else [n for n, f in by_name.items() if f.metadata.get("cli")]
    unknown = [n for n in wanted if n not in by_name]
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {unknown}")

    def decorate(fn: Callable) -> Callable:
        for name in reversed(wanted):
            fn = _click_option(by_name[name], hints[name], layered)(fn)
        return fn

    return decorate


def pop_options(cls: type, kwargs: dict[str, Any], **extra: Any) -> Any:
    """``cls(...)`` from the command's keyword arguments named like its fields (removed from
    ``kwargs``), plus ``extra``."""
    names = {f.name for f in dataclasses.fields(cls)}
    values = {n: kwargs.pop(n) for n in list(kwargs) if n in names}
    return cls(**values, **extra)


def given(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The keyword arguments the user set (layered options left at None are dropped)."""
    return {k: v for k, v in kwargs.items() if v is not None}


@contextmanager
def flags_for_options(ctx: click.Context | None = None) -> Iterator[None]:
    """Turn an :class:`OptionError` naming a field into the same error naming the command's flag."""
    ctx = ctx or click.get_current_context()
    try:
        yield
    except OptionError as exc:
        flags = {p.name: p.opts[0] for p in ctx.command.params if isinstance(p, click.Option)}
        flag = flags.get(exc.option)
        if flag is None:
            raise
        raise AdmbenchError(f"{flag} {exc.problem}", exc.path) from exc
