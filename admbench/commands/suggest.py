"""Groups that answer a mistyped subcommand with the nearest one (click does so for options already)."""

from __future__ import annotations

import difflib

import click


def nearest(name: str, choices: list[str]) -> str | None:
    """The choice closest to ``name`` (difflib's ratio at least 0.6), None when nothing is close."""
    close = difflib.get_close_matches(name, choices, n=1, cutoff=0.6)
    if not close:  # a prefix, as in ``admbench rep`` for ``reproduce``
        close = [c for c in choices if c.startswith(name)][:1] if len(name) >= 2 else []
    return close[0] if close else None


class SuggestingGroup(click.Group):
    """A click group whose "No such command" names the closest command, as click's own usage error
    for an unknown option does ("Did you mean --fresh?")."""

    def resolve_command(self, ctx: click.Context, args: list[str]) -> tuple[str | None, click.Command | None,
                                                                                list[str]]:
        name = args[0] if args else None
        if name and not name.startswith("-") and not ctx.resilient_parsing and self.get_command(ctx, name) is None:
            hint = nearest(name, self.list_commands(ctx))
            if hint is not None:
                ctx.fail(f"No such command '{name}'. Did you mean '{hint}'?")
        return super().resolve_command(ctx, args)
