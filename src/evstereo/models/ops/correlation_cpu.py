"""Compiled CPU kernels (numba) of the correlation cost volume (paper Eq. 16), forward and backward.

Features are read channel-last, ``(B, H, W, C)``: each candidate is one dot product of two
contiguous channel vectors. Work is split by image row: the gradients of row ``(b, y)`` of both
views come from row ``(b, y)`` of the volume alone, so rows run in parallel without conflicts.
"""

from __future__ import annotations

import numba
import torch

from evstereo.models.ops.compiled import torch_threads


def forward(left: torch.Tensor, right: torch.Tensor, num_disparities: int) -> torch.Tensor:
    """(B, H, W, C) left and right -> (B, H, W, D): mean over C of ``left(x) * right(x - d)``, 0 for x < d."""
    b, h, w, _ = left.shape
    out = torch.empty((b, h, w, num_disparities), dtype=left.dtype)
    with torch_threads():
        _forward_kernel(left.numpy(), right.numpy(), out.numpy())
    return out


def backward(
    left: torch.Tensor, right: torch.Tensor, grad: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Gradients of :func:`forward` for ``grad`` (B, H, W, D) (any strides): left and right, (B, H, W, C)."""
    grad_left = torch.empty_like(left)
    grad_right = torch.zeros_like(right)
    with torch_threads():
        _backward_kernel(left.numpy(), right.numpy(), grad.numpy(), grad_left.numpy(), grad_right.numpy())
    return grad_left, grad_right


@numba.njit(cache=True, nogil=True, parallel=True)
def _forward_kernel(left, right, out):
    b, h, w, c = left.shape
    candidates = out.shape[3]
    for row in numba.prange(b * h):
        n, y = row // h, row % h
        for x in range(w):
            for d in range(candidates):
                if d > x:
                    out[n, y, x, d] = 0
                    continue
                total = left.dtype.type(0)
                for k in range(c):
                    total += left[n, y, x, k] * right[n, y, x - d, k]
                out[n, y, x, d] = total / c


@numba.njit(cache=True, nogil=True, parallel=True)
def _backward_kernel(left, right, grad, grad_left, grad_right):
    b, h, w, c = left.shape
    candidates = grad.shape[3]
    for row in numba.prange(b * h):
        n, y = row // h, row % h
        for x in range(w):
            grad_left[n, y, x, :] = 0
            for d in range(min(candidates, x + 1)):
                g = grad[n, y, x, d] / c
                for k in range(c):
                    grad_left[n, y, x, k] += g * right[n, y, x - d, k]
                    grad_right[n, y, x - d, k] += g * left[n, y, x, k]
