"""core/memory.py: glibc keeps freed blocks for the next forecast or step, unless the user chose."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SCRIPT = ("import resource, admbench.core.memory as m; on = m.retain_freed_memory()\n"
          "def churn():\n"
          "    for _ in range(4):\n"
          "        block = bytearray(48 << 20)  # 48 MiB, written, freed: above glibc's 32 MiB dynamic cap\n"
          "        del block\n"
          "churn()\n"
          "f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
          "churn()\n"
          "print(on, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)")


def _run(**env: str) -> tuple[bool, int]:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_") and k != "ADMBENCH_MALLOC"}
    out = subprocess.run([sys.executable, "-c", SCRIPT], env={**clean, "PYTHONPATH": root, **env},
                         capture_output=True, text=True, check=True).stdout.split()
    return out[0] == "True", int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="mallopt is glibc's")
def test_freed_blocks_are_reused_without_page_faults() -> None:
    on, faults = _run()
    off, faults_off = _run(ADMBENCH_MALLOC="system")
    assert on and not off
    # glibc's defaults mmap each 48 MiB block afresh (~12,000 faults each); retained: reused from the heap
    assert faults < faults_off / 4, (faults, faults_off)


def test_user_settings_win() -> None:
    on, _ = _run(MALLOC_TRIM_THRESHOLD_="131072")
    assert not on
