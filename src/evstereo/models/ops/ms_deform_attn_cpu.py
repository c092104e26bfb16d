"""Compiled CPU kernels of multi-scale deformable attention (numba), forward and backward.

One loop nest per (item, head) plane: every query of the plane reads its ``L * P`` bilinear samples
straight from the plane's rows of values and accumulates them with its attention weight; nothing
per sample is materialised. The kernels take the values plane by plane, (N, M, S, Dh): a plane's
table then stays in the L2 cache (10 % faster than reading the heads interleaved, transposes
included). The backward pass walks the same samples once, scattering the value
gradient into the plane's rows (no two planes share a row, so planes run in parallel without
conflicts) and reading the four corner rows for the gradients of the weights and locations.

Conventions are :func:`evstereo.models.ops.ms_deform_attn`'s: locations ``(x, y)`` normalised to
[0, 1] (pixel ``i`` of a level of width ``W`` is centred at ``(i + 0.5) / W``), zeros outside a
level, and the gradient of a sample exactly on a pixel boundary taken from the cell it falls in
(``floor``), as ``grid_sample`` and autograd through an explicit bilinear formula do.
"""

from __future__ import annotations

import numba
import numpy as np
import torch

from evstereo.models.ops.compiled import torch_threads


def forward(planes, level_shapes, level_starts, locations, weights):
    """Values by plane (N, M, S, Dh) contiguous, level shapes (L, 2) and starts (L,) int64,
    locations (N, Q, M, L, P, 2), weights (N, Q, M, L, P) -> (N, Q, M, Dh)."""
    n, q, heads = weights.shape[:3]
    out = torch.empty((n, q, heads, planes.shape[-1]), dtype=planes.dtype)
    with torch_threads():
        _forward_kernel(
            planes.detach().numpy(),
            level_shapes,
            level_starts,
            locations.detach().numpy(),
            weights.detach().numpy(),
            out.numpy(),
        )
    return out


def forward_from_logits(planes, level_shapes, level_starts, references, offsets, inverse_sizes, logits):
    """:func:`forward` for inference, with the sampling locations and the attention weights made
    inside the loop from what the network's linear layers give, instead of two tensors of every
    sample: values by plane (N, M, S, Dh), level shapes (L, 2) and starts (L,) int64, references
    (Q, 2) ``(x, y)``, offsets (N, Q, 2 * M * L * P) in pixels, ordered (axis, head, level, point),
    inverse sizes (2, L) (``1 / W_l`` then ``1 / H_l``), logits (N, Q, M * L * P) ordered (head,
    level, point) -> (N, Q, M, Dh). The location of a sample is ``reference + offset * inverse
    size`` and its weight the softmax of its head's ``L * P`` logits, as the network computes them."""
    n, q = logits.shape[:2]
    heads = planes.shape[1]
    out = torch.empty((n, q, heads, planes.shape[-1]), dtype=planes.dtype)
    with torch_threads():
        _forward_from_logits_kernel(
            planes.detach().numpy(),
            level_shapes,
            level_starts,
            references.detach().contiguous().numpy(),
            offsets.detach().contiguous().numpy(),
            inverse_sizes.detach().contiguous().numpy(),
            logits.detach().contiguous().numpy(),
            out.numpy(),
        )
    return out


def backward(planes, level_shapes, level_starts, locations, weights, grad_out):
    """The gradients of :func:`forward` for ``grad_out`` (N, Q, M, Dh): planes (N, M, S, Dh), locations, weights."""
    grad_planes = torch.zeros_like(planes)
    grad_locations = torch.empty(locations.shape, dtype=locations.dtype)
    grad_weights = torch.empty(weights.shape, dtype=weights.dtype)
    with torch_threads():
        _backward_kernel(
            planes.detach().numpy(),
            level_shapes,
            level_starts,
            locations.detach().numpy(),
            weights.detach().numpy(),
            grad_out.detach().numpy(),
            grad_planes.numpy(),
            grad_locations.numpy(),
            grad_weights.numpy(),
        )
    return grad_planes, grad_locations, grad_weights


#: Sums may be reordered and fused (vectorised dot products); the coordinates are not: they are
#: computed in :func:`_cell`, compiled without these flags, so that they stay ``grid_sample``'s.
FAST_SUMS = {"reassoc", "contract"}

# Constants as float32: exact in both float32 and float64, and they keep float32 arithmetic float32.
_ZERO, _HALF, _ONE, _TWO = (np.float32(v) for v in (0.0, 0.5, 1.0, 2.0))


@numba.njit(cache=True, nogil=True)
def _cell(coordinate, size):
    """Pixel coordinate of a normalised one: (index of the cell's low corner, position in the cell).

    The arithmetic is ``grid_sample``'s, operation for operation (``g = 2 x - 1``, then
    ``(g + 1) * size / 2 - 1/2``), in the input's precision: a sample that lies on a pixel
    boundary (at initialisation every sample lies on a pixel centre) falls in the same cell, and
    gets the same one-sided gradient, as with ``grid_sample``.
    """
    grid = coordinate * _TWO - _ONE
    pixel = (grid + _ONE) * (np.float32(size) * _HALF) - _HALF
    low = np.floor(pixel)
    return np.int64(low), pixel - low


@numba.njit(cache=True, nogil=True, fastmath=FAST_SUMS, inline="always")
def _add_sample(plane, start, height, width, x_norm, y_norm, weight, acc):
    """Add ``weight`` times the bilinear sample at normalised ``(x_norm, y_norm)`` of the level of
    ``height x width`` rows starting at row ``start`` of ``plane`` (S, Dh) to ``acc`` (Dh,); zeros
    outside the level."""
    x0, fx = _cell(x_norm, width)
    y0, fy = _cell(y_norm, height)
    for dy in range(2):
        y = y0 + dy
        if y < 0 or y >= height:
            continue
        wy = weight * (fy if dy else _ONE - fy)
        for dx in range(2):
            x = x0 + dx
            if x < 0 or x >= width:
                continue
            corner = wy * (fx if dx else _ONE - fx)
            row = start + y * width + x
            for c in range(acc.shape[0]):
                acc[c] += corner * plane[row, c]


@numba.njit(cache=True, nogil=True, parallel=True, fastmath=FAST_SUMS)
def _forward_kernel(planes, level_shapes, level_starts, locations, weights, out):
    n, q, heads, levels, points = weights.shape
    head_dim = planes.shape[3]
    for plane in numba.prange(n * heads):
        b = plane // heads
        m = plane % heads
        acc = np.empty(head_dim, planes.dtype)
        for query in range(q):
            acc[:] = _ZERO
            for level in range(levels):
                height = level_shapes[level, 0]
                width = level_shapes[level, 1]
                start = level_starts[level]
                for point in range(points):
                    _add_sample(
                        planes[b, m],
                        start,
                        height,
                        width,
                        locations[b, query, m, level, point, 0],
                        locations[b, query, m, level, point, 1],
                        weights[b, query, m, level, point],
                        acc,
                    )
            out[b, query, m, :] = acc


@numba.njit(cache=True, nogil=True)
def _location(reference, offset, inverse_size):
    """``reference + offset * inverse_size`` rounded twice, as ``torch.addcmul`` on the CPU does."""
    return reference + offset * inverse_size


@numba.njit(cache=True, nogil=True, parallel=True, fastmath=FAST_SUMS)
def _forward_from_logits_kernel(
    planes, level_shapes, level_starts, references, offsets, inverse_sizes, logits, out
):
    n, q, samples = logits.shape
    heads, _, head_dim = planes.shape[1:]
    levels = level_shapes.shape[0]
    per_head = samples // heads
    points = per_head // levels
    for plane in numba.prange(n * heads):
        b = plane // heads
        m = plane % heads
        acc = np.empty(head_dim, planes.dtype)
        e = np.empty(per_head, planes.dtype)
        for query in range(q):
            first = m * per_head
            peak = logits[b, query, first]
            for k in range(1, per_head):
                peak = max(peak, logits[b, query, first + k])
            total = _ZERO
            for k in range(per_head):
                e[k] = np.exp(logits[b, query, first + k] - peak)
                total += e[k]
            scale = _ONE / total
            acc[:] = _ZERO
            for level in range(levels):
                height = level_shapes[level, 0]
                width = level_shapes[level, 1]
                start = level_starts[level]
                for point in range(points):
                    k = level * points + point
                    weight = e[k] * scale
                    x_norm = _location(
                        references[query, 0], offsets[b, query, first + k], inverse_sizes[0, level]
                    )
                    y_norm = _location(
                        references[query, 1], offsets[b, query, samples + first + k], inverse_sizes[1, level]
                    )
                    _add_sample(planes[b, m], start, height, width, x_norm, y_norm, weight, acc)
            out[b, query, m, :] = acc


@numba.njit(cache=True, nogil=True, parallel=True, fastmath=FAST_SUMS)
def _backward_kernel(
    planes,
    level_shapes,
    level_starts,
    locations,
    weights,
    grad_out,
    grad_planes,
    grad_locations,
    grad_weights,
):
    n, q, heads, levels, points = weights.shape
    head_dim = planes.shape[3]
    for plane in numba.prange(n * heads):
        b = plane // heads
        m = plane % heads
        grad = np.empty(head_dim, planes.dtype)
        dots = np.empty(4, planes.dtype)  # <corner row, grad> for corners (y0,x0), (y0,x1), (y1,x0), (y1,x1)
        for query in range(q):
            grad[:] = grad_out[b, query, m, :]
            for level in range(levels):
                height = level_shapes[level, 0]
                width = level_shapes[level, 1]
                start = level_starts[level]
                for point in range(points):
                    weight = weights[b, query, m, level, point]
                    x0, fx = _cell(locations[b, query, m, level, point, 0], width)
                    y0, fy = _cell(locations[b, query, m, level, point, 1], height)
                    for dy in range(2):
                        y = y0 + dy
                        wy = fy if dy else _ONE - fy
                        for dx in range(2):
                            x = x0 + dx
                            dot = 0.0
                            if 0 <= y < height and 0 <= x < width:
                                corner = weight * wy * (fx if dx else _ONE - fx)
                                row = start + y * width + x
                                for c in range(head_dim):
                                    dot += planes[b, m, row, c] * grad[c]
                                    grad_planes[b, m, row, c] += corner * grad[c]
                            dots[2 * dy + dx] = dot
                    grad_weights[b, query, m, level, point] = (1 - fy) * (
                        (1 - fx) * dots[0] + fx * dots[1]
                    ) + fy * ((1 - fx) * dots[2] + fx * dots[3])
                    grad_locations[b, query, m, level, point, 0] = (
                        weight * width * ((1 - fy) * (dots[1] - dots[0]) + fy * (dots[3] - dots[2]))
                    )
                    grad_locations[b, query, m, level, point, 1] = (
                        weight * height * ((1 - fx) * (dots[2] - dots[0]) + fx * (dots[3] - dots[1]))
                    )
