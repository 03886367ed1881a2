"""The developers' bench: measurements for changing admbench, not for using it.

``admbench bench ...`` gives a user their own machine's figures. What lives here answers a
developer's questions about a change: :mod:`benchmarks.floor` (the matrix products and random draws
of a forecast or a training step replayed alone: the floor no exact speed-up goes below) and
:mod:`benchmarks.baseline` (this checkout timed side by side with another one). Run from a checkout's
root, e.g. ``python -m benchmarks.floor inference`` or ``python -m benchmarks.baseline inference
--baseline ../other-checkout``. The folder is not installed with the package, and nothing in
``admbench`` imports it.
"""

from __future__ import annotations

import click

from admbench.errors import AdmbenchError


class Lab(click.Group):
    """A click group keeping admbench's exit contract: bad input is one stderr line and exit 2."""

    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except AdmbenchError as exc:
            click.echo(f"{ctx.command_path}: error: {exc}", err=True)
            raise click.exceptions.Exit(2) from None
