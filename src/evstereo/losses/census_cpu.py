"""Compiled CPU kernels (numba) of the smooth census transform, forward and backward.

``code(y, x) = sum over the window offsets (i, j) != 0 of 2^(|i| + |j|) * s(I(y', x') - I(y, x))``
with ``(y', x') = (y + j, x + i)`` clamped into the image (replicated border) and the smooth sign
``s(d) = d / sqrt(d^2 + c)``, offset by offset and row by row (vectorised along the rows), in the
image's precision. The backward pass adds ``2^(|i| + |j|) * s'(d) * grad(y, x)`` to the neighbour
and subtracts it from the centre.
"""

from __future__ import annotations

import numba
import numpy as np
import torch

#: Reordered, fused arithmetic (vectorised loops); NaN and infinity keep their meaning.
FAST = {"reassoc", "contract", "arcp", "afn"}


def forward(image: torch.Tensor, radius: int, sign_constant: float) -> torch.Tensor:
    """(B, 1, H, W) contiguous -> (B, 1, H, W) census codes."""
    out = torch.empty_like(image)
    _forward_kernel(image.detach().numpy(), radius, sign_constant, out.numpy())
    return out


def backward(image: torch.Tensor, grad: torch.Tensor, radius: int, sign_constant: float) -> torch.Tensor:
    """The gradient of :func:`forward` for ``grad`` (B, 1, H, W) contiguous: (B, 1, H, W)."""
    grad_image = torch.zeros_like(image)
    _backward_kernel(image.detach().numpy(), grad.numpy(), radius, sign_constant, grad_image.numpy())
    return grad_image


@numba.njit(cache=True, nogil=True, fastmath=FAST)
def _forward_kernel(image, radius, sign_constant, out):
    n, _, h, w = image.shape
    c = image.dtype.type(sign_constant)
    out[:] = 0
    for b in range(n):
        for j in range(-radius, radius + 1):
            for i in range(-radius, radius + 1):
                if i == 0 and j == 0:
                    continue
                weight = image.dtype.type(2.0 ** (abs(i) + abs(j)))
                for y in range(h):
                    yy = min(max(y + j, 0), h - 1)
                    row, source, code = image[b, 0, y], image[b, 0, yy], out[b, 0, y]
                    for x in range(w):
                        d = source[min(max(x + i, 0), w - 1)] - row[x]
                        code[x] += weight * d / np.sqrt(d * d + c)


@numba.njit(cache=True, nogil=True, fastmath=FAST)
def _backward_kernel(image, grad, radius, sign_constant, grad_image):
    n, _, h, w = image.shape
    c = image.dtype.type(sign_constant)
    slopes = np.empty(w, image.dtype)
    for b in range(n):
        for j in range(-radius, radius + 1):
            for i in range(-radius, radius + 1):
                if i == 0 and j == 0:
                    continue
                weight = image.dtype.type(2.0 ** (abs(i) + abs(j)))
                for y in range(h):
                    yy = min(max(y + j, 0), h - 1)
                    row, source, g = image[b, 0, y], image[b, 0, yy], grad[b, 0, y]
                    for x in range(w):
                        d = source[min(max(x + i, 0), w - 1)] - row[x]
                        q = d * d + c
                        slopes[x] = weight * c / (q * np.sqrt(q)) * g[x]
                    centre, neighbour = grad_image[b, 0, y], grad_image[b, 0, yy]
                    for x in range(w):
                        centre[x] -= slopes[x]
                    for x in range(w):
                        neighbour[min(max(x + i, 0), w - 1)] += slopes[x]
