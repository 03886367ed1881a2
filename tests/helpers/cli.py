"""Run the installed ``admbench`` entry point in a subprocess, as a user's shell does.

Click's ``CliRunner`` calls the command in-process in standalone mode, so it cannot see what the
console script does with exit codes (``submit validate`` once exited 0 under the entry point
while CliRunner saw 1). The exit-status tests therefore go through the real entry point: the
``admbench`` script beside the running interpreter (or on PATH), else ``python -m admbench``.
``PYTHONPATH`` points at this checkout so the script runs the code under test.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def entry_point() -> list[str]:
    """The command that starts the installed CLI."""
    beside = Path(sys.executable).with_name("admbench")
    if beside.is_file():
        return [str(beside)]
    found = shutil.which("admbench")
    return [found] if found else [sys.executable, "-m", "admbench"]


@dataclass(frozen=True)
class Result:
    code: int
    out: str
    err: str

    def __str__(self) -> str:  # shown by pytest when an assertion on a Result fails
        return f"exit {self.code}\n--- stdout\n{self.out[-2000:]}\n--- stderr\n{self.err[-2000:]}"


def run_admbench(*args: object, cwd: Path | None = None, timeout: float = 300) -> Result:
    """``admbench ARGS...`` in a subprocess (one torch thread, this checkout first on the path)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1", "COLUMNS": "200"}
    proc = subprocess.run([*entry_point(), *map(str, args)], capture_output=True, text=True, timeout=timeout,
                          env=env, cwd=cwd or REPO)
    return Result(proc.returncode, proc.stdout, proc.stderr)


def assert_user_error(res: Result, *needles: object) -> str:
    """Exit 2 with exactly one line on stderr, ``admbench: error: ...``, holding each needle (e.g. the
    file's name), and no traceback anywhere. Returns that line."""
    assert res.code == 2, res
    assert "Traceback" not in res.err + res.out, res
    lines = res.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("admbench: error: "), res
    for needle in needles:
        assert str(needle) in lines[0], f"{needle!r} not in {lines[0]!r}"
    return lines[0]


def assert_usage_error(res: Result, *needles: object) -> None:
    """Exit 2 from click's own argument checking: a usage line and an ``Error:`` line, no traceback."""
    assert res.code == 2, res
    assert "Traceback" not in res.err + res.out and "Error: " in res.err, res
    for needle in needles:
        assert str(needle) in res.err, f"{needle!r} not in stderr"


def admbench_in_process(*args: object) -> Result:
    """``admbench ARGS...`` through click's runner in this process: the same command, output and exit
    status without an interpreter's start-up, for tests whose point is what a command does rather
    than how the entry point exits (that is :func:`run_admbench`'s)."""
    from click.testing import CliRunner

    from admbench.cli import cli

    res = CliRunner().invoke(cli, [str(a) for a in args], prog_name="admbench")
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception
    return Result(res.exit_code, res.stdout, res.stderr)


def main_in_process(capsys, *args: object) -> tuple[int, str, str]:  # noqa: ANN001 - pytest's capsys
    """``admbench ARGS...`` through :func:`admbench.cli.main` in this process (its one-line error and exit
    status 2 included): ``(exit status, stdout, stderr)``, read from pytest's ``capsys``."""
    from admbench.cli import main

    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err
