"""Keeping freed memory for reuse: large tensors without page faults, for inference on the CPU.

glibc's ``malloc`` gives every allocation above its mmap threshold (128 KiB to 32 MiB, adapted as
the program runs) fresh pages from the kernel and returns them on ``free``, so each of the
network's full-resolution feature maps (tens of MB at 480x640) is page-faulted in anew on every
frame. :func:`keep_freed_memory` raises the threshold and the heap's trim threshold so that freed
blocks stay in the process and are reused: the ``small`` network's forward at 480x640 took x0.90
of the time with 2 threads and x0.82 with 1 (``benchmarks/bench_allocator.py``,
docs/performance.md). The price is a resident size that stays at its peak. It changes the whole
process, so the ``predict`` command calls it, not the library.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

#: mallopt parameters (glibc's malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: Allocations below 1 GiB come from the heap; the heap is trimmed only above 2 GiB free at its top.
MMAP_THRESHOLD = 1 << 30
TRIM_THRESHOLD = (1 << 31) - 1


@functools.cache
def keep_freed_memory() -> bool:
    """Set glibc's thresholds (see the module doc) once; False where the C library is not glibc."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):  # no glibc: macOS, musl, Windows
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    )
