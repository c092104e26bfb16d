"""Multi-scale deformable attention as plain gathers: the formulation that exports well to ONNX.

The same sums as :func:`~evstereo.models.ops.ms_deform_attn.ms_deform_attn` (each query, in each
head, reads ``P`` bilinear samples on each of ``L`` levels and weights them), written with ops every
exporter lowers to one ONNX node each: indexing (``GatherND``), ``floor``, ``clamp``, products and a
sum. Level by level and corner by corner, the corner rows of all samples are gathered from a
channel-last table of the level with a zero border, one pixel wide at the top and left and two at
the bottom and right (samples outside the level are clamped into the border and read zeros, no
mask), weighted by the bilinear corner weight times the attention weight and added up; each level's
sum is then reduced over the points once (onnxruntime's ``ReduceSum`` over the short points axis
is slow: one per corner took about 30 % of the small model's time). Autograd differentiates it as
written, so it needs no backward of its own. It holds ``2 * N * Lq * M * P * Dh`` values at a time
(one level): more memory than the eager paths, which keep one chunk of queries, the price of a
graph without loops.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F


def ms_deform_attn_gather(
    value: torch.Tensor,
    spatial_shapes: Sequence[tuple[int, int]],
    sampling_locations: torch.Tensor,
    attention_weights: torch.Tensor,
) -> torch.Tensor:
    """Sum, per query and head, of bilinear samples of ``value`` weighted by ``attention_weights``.

    Args:
        value: (N, S, M, Dh), the ``L`` levels flattened row-major one after the other.
        spatial_shapes: ``L`` pairs ``(H_l, W_l)`` of Python ints.
        sampling_locations: (N, Lq, M, L, P, 2), ``(x, y)`` normalised to [0, 1] over each level,
            pixel centres at ``((i + 0.5) / W_l, (j + 0.5) / H_l)``; points outside read zeros.
        attention_weights: (N, Lq, M, L, P).

    Returns:
        (N, Lq, M, Dh) in the inputs' dtype.
    """
    n, _, heads, head_dim = value.shape
    num_queries = sampling_locations.shape[1]
    item = torch.arange(n, device=value.device).view(n, 1, 1, 1)
    head = torch.arange(heads, device=value.device).view(1, 1, heads, 1)
    out = None
    sizes = [h * w for h, w in spatial_shapes]
    for level, ((h, w), part) in enumerate(zip(spatial_shapes, value.split(sizes, dim=1))):
        table = F.pad(part.reshape(n, h, w, heads * head_dim), (0, 0, 1, 2, 1, 2)).reshape(-1, head_dim)
        x, fx = _bordered_cell(sampling_locations[:, :, :, level, :, 0], w)
        y, fy = _bordered_cell(sampling_locations[:, :, :, level, :, 1], h)
        row = (w + 3) * heads
        top_left = ((item * (h + 3) + y) * (w + 3) + x) * heads + head
        weight = attention_weights[:, :, :, level]
        lower = weight * fy
        upper = weight - lower
        corners = (
            (top_left, upper - upper * fx),
            (top_left + heads, upper * fx),
            (top_left + row, lower - lower * fx),
            (top_left + row + heads, lower * fx),
        )
        weighted = None
        for index, corner_weight in corners:
            term = table[index] * corner_weight.unsqueeze(-1)
            weighted = term if weighted is None else weighted + term
        level_sum = weighted.sum(dim=3)
        out = level_sum if out is None else out + level_sum
    return out.reshape(n, num_queries, heads, head_dim)


def _bordered_cell(coordinate: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Cell index (int64) in bordered pixels and position in the cell of a normalised coordinate.

    The pixel coordinate is computed as ``grid_sample`` computes it from ``2 * coordinate - 1``, so
    that a sample on a pixel centre (a kink of bilinear sampling) falls into ``grid_sample``'s cell
    and gets its gradient. In bordered pixels the level spans [1, size] and the zero border sits at 0
    and at size + 1, size + 2: a sample at the right or bottom edge or beyond lies in the cell
    [size + 1, size + 2], all border, as ``grid_sample`` puts it between two outside pixels (zero
    value, zero gradient). Shapes as ``coordinate``'s.
    """
    pixel = (((2 * coordinate - 1) + 1) * size - 1) / 2
    pixel = pixel.clamp(-1, size)
    low = pixel.detach().floor()
    return low.long() + 1, pixel - low
