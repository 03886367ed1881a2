"""The one device resolver: what ``--device auto|cpu|cuda[:N]`` means, for every command.

Training under torchrun passes its ``LOCAL_RANK`` so that a plain ``cuda`` means this rank's GPU;
everything else (eval, tables, render, submit, benchmarks) resolves the same spec the same way.
"""

from __future__ import annotations

import torch

from admbench.errors import OptionError


def resolve_device(spec: str, local_rank: int | None = None) -> str:
    """``auto`` -> ``cuda`` when available, else ``cpu``; ``cuda`` -> ``cuda:<local_rank>`` when a rank
    is given; a CUDA device that is not there, or a spec torch cannot parse, is an OptionError
    naming ``device`` (the CLI says ``--device``)."""
    if spec == "auto":
        spec = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(spec)
    except (RuntimeError, TypeError) as exc:
        raise OptionError("device", f"must be auto, cpu or cuda[:N], got {spec!r}") from exc
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise OptionError("device", f"{spec!r}: CUDA is not available (torch {torch.__version__})")
        if device.index is None and local_rank is not None:
            device = torch.device("cuda", local_rank)
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise OptionError("device", f"{spec!r}: only {torch.cuda.device_count()} CUDA device(s) here")
        return str(device)
    return spec
