"""A compiled CPU kernel (numba) of EAA's last step, for inference: the softmax over the channels and
the weighted sum of the event stack in one pass over the pixels, nothing in between materialised.

The channels are read as a channels-last tensor holds them, ``(B, H, W, L)``, so a pixel's ``L``
logits and values are contiguous; work is split by image row.
"""

from __future__ import annotations

import math

import numba
import torch

from evstereo.models.ops.compiled import torch_threads


def softmax_weighted_sum(logits: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """(B, H, W, L) logits and values -> (B, H, W): ``sum_l softmax(logits)_l * values_l``."""
    logits, values = logits.detach().contiguous(), values.detach().contiguous()
    out = torch.empty(logits.shape[:3], dtype=logits.dtype)
    with torch_threads():
        _kernel(logits.numpy(), values.numpy(), out.numpy())
    return out


@numba.njit(cache=True, nogil=True, parallel=True)
def _kernel(logits, values, out):
    b, h, w, channels = logits.shape
    for row in numba.prange(b * h):
        n, y = row // h, row % h
        for x in range(w):
            peak = logits[n, y, x, 0]
            for k in range(1, channels):
                peak = max(peak, logits[n, y, x, k])
            weights = logits.dtype.type(0)
            total = logits.dtype.type(0)
            for k in range(channels):
                e = math.exp(logits[n, y, x, k] - peak)
                weights += e
                total += e * values[n, y, x, k]
            out[n, y, x] = total / weights
