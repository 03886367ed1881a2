"""Training's determinism switch sets torch's flag without importing TorchInductor (a fixed
cost: ``torch.use_deterministic_algorithms`` imports inductor and dynamo, 5 s per ``train``)."""

from __future__ import annotations

import subprocess
import sys


def test_switch_sets_the_flag_and_leaves_inductor_unloaded():
    code = (
        "import sys, torch\n"
        "from admbench.training.loop import set_deterministic\n"
        "set_deterministic(True, warn_only=True)\n"
        "assert torch.are_deterministic_algorithms_enabled()\n"
        "assert torch.is_deterministic_algorithms_warn_only_enabled()\n"
        "assert 'torch._inductor.config' not in sys.modules, 'inductor was imported'\n"
        "set_deterministic(False, warn_only=False)\n"
        "assert not torch.are_deterministic_algorithms_enabled()\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
