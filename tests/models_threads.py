"""One torch thread for the model tests: tiny tensors gain nothing from two threads, and on a busy
2-core machine spinning OpenMP workers make each step ~20x slower."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread() -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
