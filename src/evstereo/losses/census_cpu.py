"""Compiled CPU kernels (numba) of the smooth census transform, forward and backward.

``code(y, x) = sum over the window offsets (i, j) != 0 of 2^(|i| + |j|) * s(I(y', x') - I(y, x))``
with ``(y', x') = (y + j, x + i)`` clamped into the image (replicated border) and the smooth sign
``s(d) = d / sqrt(d^2 + c)``. One pass over the pixels in each direction; the backward pass adds
``2^(|i| + |j|) * s'(d) * grad(y, x)`` to the neighbour and subtracts it from the centre.
"""

from __future__ import annotations

import numba
import numpy as np
import torch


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


@numba.njit(cache=True, nogil=True)
def _forward_kernel(image, radius, sign_constant, out):
    n, _, h, w = image.shape
    for b in range(n):
        for y in range(h):
            for x in range(w):
                centre = image[b, 0, y, x]
                code = 0.0
                for j in range(-radius, radius + 1):
                    yy = min(max(y + j, 0), h - 1)
                    for i in range(-radius, radius + 1):
                        if i == 0 and j == 0:
                            continue
                        xx = min(max(x + i, 0), w - 1)
                        d = image[b, 0, yy, xx] - centre
                        code += 2.0 ** (abs(i) + abs(j)) * d / np.sqrt(d * d + sign_constant)
                out[b, 0, y, x] = code


@numba.njit(cache=True, nogil=True)
def _backward_kernel(image, grad, radius, sign_constant, grad_image):
    n, _, h, w = image.shape
    for b in range(n):
        for y in range(h):
            for x in range(w):
                centre = image[b, 0, y, x]
                g = grad[b, 0, y, x]
                if g == 0:
                    continue
                total = 0.0
                for j in range(-radius, radius + 1):
                    yy = min(max(y + j, 0), h - 1)
                    for i in range(-radius, radius + 1):
                        if i == 0 and j == 0:
                            continue
                        xx = min(max(x + i, 0), w - 1)
                        d = image[b, 0, yy, xx] - centre
                        q = d * d + sign_constant
                        slope = 2.0 ** (abs(i) + abs(j)) * sign_constant / (q * np.sqrt(q)) * g
                        grad_image[b, 0, yy, xx] += slope
                        total += slope
                grad_image[b, 0, y, x] -= total
