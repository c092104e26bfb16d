"""Compiled CPU kernels (numba) of training-mode BatchNorm with a fused (leaky) ReLU, channels-last.

A channels-last (N, C, H, W) tensor is a (pixels, C) matrix in memory. With few channels (4-32
here) rows are too short to vectorise, so the kernels read it as rows of ``lcm(C, 16)`` values
(several pixels per row) against per-column constants tiled to that width. Forward: one pass for
the per-channel sums (float32 partial sums over blocks of rows, accumulated in float64, around a
shift for accuracy), one pass for ``act(x * scale + shift)``. Backward: one pass for the two
per-channel sums of the gradient, one for the input's gradient ``a * g' + b * (x - mean) + k``.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch

from evstereo.models.ops.compiled import torch_threads

#: Rows summed in the input's precision before they join the float64 totals.
BLOCK_ROWS = 64
VECTOR = 16


def tile_width(channels: int, pixels: int) -> int:
    """Values per kernel row: ``lcm(channels, 16)`` when the pixels fill such rows, else ``channels``."""
    width = channels * VECTOR // math.gcd(channels, VECTOR)
    return width if (pixels * channels) % width == 0 else channels


def rows(x: torch.Tensor, width: int) -> np.ndarray:
    """A channels-last (N, C, H, W) tensor as the (N * H * W * C / width, width) array it is in memory."""
    return x.detach().permute(0, 2, 3, 1).view(-1, width).numpy()


def tiled(per_channel: torch.Tensor, width: int, dtype: torch.dtype) -> np.ndarray:
    """(C,) constants repeated to a kernel row of ``width`` values."""
    return per_channel.to(dtype).repeat(width // per_channel.numel()).numpy()


def channel_sums(x: np.ndarray, shift: np.ndarray, channels: int) -> tuple[np.ndarray, np.ndarray]:
    """Per channel, float64: sum of ``x - shift`` and of its square."""
    with torch_threads():
        sums = _shifted_sums(x, shift, numba.get_num_threads())
    return _fold(sums[0], channels), _fold(sums[1], channels)


def normalise(x, mean, scale, bias, slope: float, out) -> None:
    """``out = act((x - mean) * scale + bias)``, ``act(v) = v if v > 0 else slope * v`` (slope 1: identity)."""
    with torch_threads():
        _normalise(x, mean, scale, bias, x.dtype.type(slope), out)


def gradient_sums(
    grad: np.ndarray, out: np.ndarray, x: np.ndarray, mean: np.ndarray, slope: float, channels: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per channel, float64: sum of ``g' = grad * act'(out)`` and of ``g' * (x - mean)``."""
    with torch_threads():
        sums = _gradient_sums(grad, out, x, mean, x.dtype.type(slope), numba.get_num_threads())
    return _fold(sums[0], channels), _fold(sums[1], channels)


def input_gradient(grad, out, x, mean, slope: float, a, b, k, result) -> None:
    """``result = a * g' + b * (x - mean) + k`` with ``g' = grad * act'(out)``, per tiled column."""
    with torch_threads():
        _input_gradient(grad, out, x, mean, x.dtype.type(slope), a, b, k, result)


def _fold(sums: np.ndarray, channels: int) -> np.ndarray:
    return sums.reshape(-1, channels).sum(0)


@numba.njit(cache=True, nogil=True, parallel=True)
def _shifted_sums(x, shift, chunks):
    total_rows, width = x.shape
    per_chunk = (total_rows + chunks - 1) // chunks
    totals = np.zeros((chunks, 2, width))
    for chunk in numba.prange(chunks):
        first, last = chunk * per_chunk, min(total_rows, (chunk + 1) * per_chunk)
        sum1 = np.zeros(width, x.dtype)
        sum2 = np.zeros(width, x.dtype)
        for block in range(first, last, BLOCK_ROWS):
            sum1[:] = 0
            sum2[:] = 0
            for i in range(block, min(last, block + BLOCK_ROWS)):
                for j in range(width):
                    v = x[i, j] - shift[j]
                    sum1[j] += v
                    sum2[j] += v * v
            for j in range(width):
                totals[chunk, 0, j] += sum1[j]
                totals[chunk, 1, j] += sum2[j]
    return totals.sum(0)


@numba.njit(cache=True, nogil=True, parallel=True)
def _normalise(x, mean, scale, bias, slope, out):
    total_rows, width = x.shape
    for i in numba.prange(total_rows):
        for j in range(width):
            v = (x[i, j] - mean[j]) * scale[j] + bias[j]
            out[i, j] = v if v > 0 else slope * v  # NaN stays NaN


@numba.njit(cache=True, nogil=True, parallel=True)
def _gradient_sums(grad, out, x, mean, slope, chunks):
    total_rows, width = x.shape
    per_chunk = (total_rows + chunks - 1) // chunks
    totals = np.zeros((chunks, 2, width))
    one = x.dtype.type(1)
    for chunk in numba.prange(chunks):
        first, last = chunk * per_chunk, min(total_rows, (chunk + 1) * per_chunk)
        sum1 = np.zeros(width, x.dtype)
        sum2 = np.zeros(width, x.dtype)
        for block in range(first, last, BLOCK_ROWS):
            sum1[:] = 0
            sum2[:] = 0
            for i in range(block, min(last, block + BLOCK_ROWS)):
                for j in range(width):
                    g = grad[i, j] * (one if out[i, j] > 0 else slope)
                    sum1[j] += g
                    sum2[j] += g * (x[i, j] - mean[j])
            for j in range(width):
                totals[chunk, 0, j] += sum1[j]
                totals[chunk, 1, j] += sum2[j]
    return totals.sum(0)


@numba.njit(cache=True, nogil=True, parallel=True)
def _input_gradient(grad, out, x, mean, slope, a, b, k, result):
    total_rows, width = x.shape
    one = x.dtype.type(1)
    for i in numba.prange(total_rows):
        for j in range(width):
            g = grad[i, j] * (one if out[i, j] > 0 else slope)
            result[i, j] = a[j] * g + b[j] * (x[i, j] - mean[j]) + k[j]
