"""Compiled CPU kernels (numba) of training-mode BatchNorm with a fused (leaky) ReLU, channels-last.

A channels-last (N, C, H, W) tensor is a (pixels, C) matrix in memory. With few channels (4-32
here) rows are too short to vectorise, so the kernels read it as rows of ``lcm(C, 16)`` values
(several pixels per row) against per-column constants tiled to that width. Forward: one pass for
the per-channel sums (in the input's precision over blocks of rows, accumulated in float64, around
the first pixel's values for accuracy), one pass for ``act((x - mean) * scale + bias)``. Backward:
one pass for the two per-channel sums of the gradient, one for the input's gradient. Each
direction is one compiled call: per-channel arithmetic and the running statistics included, since
a handful of small PyTorch operations per call would cost more than the passes themselves.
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


def forward(x, out, gamma, beta, running_mean, running_var, momentum, eps, slope):
    """Normalise the rows ``x`` into ``out``; update the running statistics (None: none).

    ``gamma``, ``beta``: (C,) arrays. Returns the batch mean and ``1 / sqrt(var + eps)``, (C,) float64.
    """
    track = running_mean is not None
    if not track:
        running_mean = running_var = np.empty(0, x.dtype)
    with torch_threads():
        return _forward(
            x, out, gamma, beta, running_mean, running_var, track, momentum, eps, x.dtype.type(slope),
            gamma.shape[0], numba.get_num_threads(),
        )  # fmt: skip


def backward(grad, out, x, mean, inverse_std, gamma, slope, grad_x):
    """The input's gradient into ``grad_x``; returns the per-channel sums ``(sum g', sum g' (x - mean))``
    (float64), where ``g' = grad * act'(out)``: the bias's gradient and ``1 / inverse_std`` times the weight's."""
    with torch_threads():
        return _backward(
            grad, out, x, mean, inverse_std, gamma, x.dtype.type(slope), grad_x, numba.get_num_threads()
        )


@numba.njit(cache=True, nogil=True)
def _tile(per_channel, width, dtype):
    tiled = np.empty(width, dtype)
    for j in range(width):
        tiled[j] = per_channel[j % per_channel.shape[0]]
    return tiled


@numba.njit(cache=True, nogil=True)
def _fold(per_column, channels):
    per_channel = np.zeros(channels)
    for j in range(per_column.shape[0]):
        per_channel[j % channels] += per_column[j]
    return per_channel


@numba.njit(cache=True, nogil=True, parallel=True)
def _column_sums(x, shift, chunks):
    """Sums over the rows of ``x - shift`` and of its square, per column (float64)."""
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
def _forward(x, out, gamma, beta, running_mean, running_var, track, momentum, eps, slope, channels, chunks):
    total_rows, width = x.shape
    count = total_rows * width // channels
    shift = _tile(x[0, :channels].astype(np.float64), width, x.dtype)
    sums = _column_sums(x, shift, chunks)
    sum1, sum2 = _fold(sums[0], channels), _fold(sums[1], channels)
    shifted_mean = sum1 / count
    var = np.maximum(sum2 / count - shifted_mean * shifted_mean, 0.0)
    mean = shift[:channels].astype(np.float64) + shifted_mean
    inverse_std = 1.0 / np.sqrt(var + eps)
    if track:
        for c in range(channels):
            running_mean[c] = (1 - momentum) * running_mean[c] + momentum * mean[c]
            running_var[c] = (1 - momentum) * running_var[c] + momentum * var[c] * count / (count - 1)
    mean_t = _tile(mean, width, x.dtype)
    scale_t = _tile(gamma.astype(np.float64) * inverse_std, width, x.dtype)
    bias_t = _tile(beta, width, x.dtype)
    for i in numba.prange(total_rows):
        for j in range(width):
            v = (x[i, j] - mean_t[j]) * scale_t[j] + bias_t[j]
            out[i, j] = v if v > 0 else slope * v  # NaN stays NaN
    return mean, inverse_std


@numba.njit(cache=True, nogil=True, parallel=True)
def _backward(grad, out, x, mean, inverse_std, gamma, slope, grad_x, chunks):
    total_rows, width = x.shape
    channels = mean.shape[0]
    count = total_rows * width // channels
    one = x.dtype.type(1)
    mean_t = _tile(mean, width, x.dtype)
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
                    g = grad[i, j] * (one if out[i, j] > 0 else slope)
                    sum1[j] += g
                    sum2[j] += g * (x[i, j] - mean_t[j])
            for j in range(width):
                totals[chunk, 0, j] += sum1[j]
                totals[chunk, 1, j] += sum2[j]
    sums = totals.sum(0)
    sum_grad, sum_grad_x = _fold(sums[0], channels), _fold(sums[1], channels)
    # d/dx of gamma * (x - mean) * inverse_std + beta, batch statistics included: a g' + b (x - mean) + k.
    a = gamma.astype(np.float64) * inverse_std
    a_t = _tile(a, width, x.dtype)
    b_t = _tile(-a * inverse_std * inverse_std * sum_grad_x / count, width, x.dtype)
    k_t = _tile(-a * sum_grad / count, width, x.dtype)
    for i in numba.prange(total_rows):
        for j in range(width):
            g = grad[i, j] * (one if out[i, j] > 0 else slope)
            grad_x[i, j] = a_t[j] * g + b_t[j] * (x[i, j] - mean_t[j]) + k_t[j]
    return sum_grad, sum_grad_x
