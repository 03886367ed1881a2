"""The one device resolver: what ``--device auto|cpu|cuda[:N]`` means."""

from __future__ import annotations

import torch

from admbench.errors import AdmbenchError


def resolve_device(spec: str) -> str:
    """``auto`` -> cuda when available, else cpu; anything else is checked by torch."""
    if spec == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if spec.startswith("cuda") and not torch.cuda.is_available():
        raise AdmbenchError(f"device {spec!r}: CUDA is not available")
    return spec
