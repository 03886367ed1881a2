"""A mistyped subcommand or option is answered with the nearest one (exit 2, click's usage error)."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from admbench.cli import cli
from admbench.commands.suggest import nearest


@pytest.mark.parametrize(("args", "hint"), [
    (["demp"], "Did you mean 'demo'?"),
    (["reprodce"], "Did you mean 'reproduce'?"),
    (["bench", "convrt"], "Did you mean 'convert'?"),
    (["table", "acuracy"], "Did you mean 'accuracy'?"),
    (["submit", "valdate"], "Did you mean 'validate'?"),
    (["maps", "quer"], "Did you mean 'query'?"),
    (["demo", "--fesh"], "Did you mean '--fresh'?"),
    (["train", "--epoch", "3"], "Did you mean '--epochs'?"),
])
def test_a_typo_gets_the_nearest_name(args: list[str], hint: str) -> None:
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2 and hint in res.stderr, res.stderr


def test_nothing_close_gets_no_guess() -> None:
    res = CliRunner().invoke(cli, ["xyzzy"])
    assert res.exit_code == 2 and "No such command 'xyzzy'." in res.stderr and "Did you mean" not in res.stderr
    assert nearest("rep", ["render", "reproduce"]) == "reproduce" and nearest("q", ["query"]) is None
