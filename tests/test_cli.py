from __future__ import annotations

import subprocess
import sys

from admbench import __version__


def test_version_and_help() -> None:
    out = subprocess.run([sys.executable, "-m", "admbench", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and __version__ in out.stdout
    out = subprocess.run([sys.executable, "-m", "admbench", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "Commands:" in out.stdout


def test_unknown_command_fails() -> None:
    out = subprocess.run([sys.executable, "-m", "admbench", "no-such-command"], capture_output=True, text=True)
    assert out.returncode == 2 and "No such command 'no-such-command'" in out.stderr, out.stderr
