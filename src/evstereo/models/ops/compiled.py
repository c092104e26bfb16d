"""What the compiled (numba) CPU kernels of the model share: when they apply, and their threads.

The kernels serve CPU tensors of float32 or float64, eagerly and under ``torch.compile`` (they are
registered as operators with ``torch.library.custom_op``, forward and backward, so a compiled graph
calls them without a break); CUDA tensors, other dtypes and calls made while tracing, scripting or
exporting take the PyTorch formulation beside each kernel (which is also what the tests compare the
kernels against).
"""

from __future__ import annotations

import contextlib

import numba
import torch

from evstereo.models.ops.export import exporting

DTYPES = (torch.float32, torch.float64)
_enabled = True


def kernels_apply(*tensors: torch.Tensor) -> bool:
    """True when the compiled kernels can take these tensors (CPU, float32/64, not tracing or exporting)."""
    return (
        _enabled
        and not exporting()
        and all(t.device.type == "cpu" and t.dtype in DTYPES for t in tensors)
        and not torch.jit.is_tracing()
        and not torch.jit.is_scripting()
    )


@contextlib.contextmanager
def disabled():
    """Within this block every operator takes its PyTorch formulation (tests, comparisons)."""
    global _enabled
    saved, _enabled = _enabled, False
    try:
        yield
    finally:
        _enabled = saved


@contextlib.contextmanager
def torch_threads():
    """Run numba's parallel loops on torch's thread count, and leave torch's as it was.

    With the OpenMP threading layer numba and torch share one runtime: a parallel launch sets its
    thread count to numba's, which would otherwise silently change torch's.
    """
    threads = torch.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        if torch.get_num_threads() != threads:
            torch.set_num_threads(threads)
