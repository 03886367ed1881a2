"""Keep freed heap memory in the process (glibc), so a forward pass does not page-fault its tensors in.

A forecast or a training step allocates the same large tensors every call ([E, D] edge features of
a few MiB each). With glibc's defaults those are either mmap'd (above the dynamic mmap threshold)
or handed back to the kernel when the top of the heap is trimmed, so the next call touches fresh
pages: 2,800-8,800 minor page faults per ADM-5 forecast at the paper's size, several
microseconds each on a VM (zeroing included); keeping freed memory cut the forecast's CPU time by
up to a fifth on a 2-core VM (docs/models.md, with the loads of those runs). :func:`retain_freed_memory` raises glibc's mmap and trim thresholds (mallopt)
so freed blocks are reused; resident memory then stays at the process's peak instead of shrinking
between calls. PyTorch's CPU tuning guide recommends jemalloc/tcmalloc for the same reason; this
is the dependency-free part of that.

It does nothing off glibc, or when ``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` are set
(the user chose), or with ``ADMBENCH_MALLOC=system`` (glibc's defaults kept, e.g. to time them).
"""

from __future__ import annotations

import ctypes
import os
import sys

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 256 << 20  # blocks below this come from the heap (and are reused), not from mmap
TRIM_THRESHOLD = 1 << 30  # free memory at the heap's top kept up to this

_state: dict[str, bool] = {}


def retain_freed_memory() -> bool:
    """Set glibc's thresholds once per process; True when they are in effect (idempotent, cheap)."""
    if "on" in _state:
        return _state["on"]
    _state["on"] = _apply()
    return _state["on"]


def _apply() -> bool:
    if os.environ.get("ADMBENCH_MALLOC", "").lower() == "system":
        return False
    if "MALLOC_MMAP_THRESHOLD_" in os.environ or "MALLOC_TRIM_THRESHOLD_" in os.environ:
        return False
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl, ...)
        return False
    # both: setting either one turns off glibc's dynamic thresholds, so one alone faults as much
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
