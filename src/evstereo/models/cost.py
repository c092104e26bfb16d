"""Correlation cost volume pyramid (paper Eq. 16).

On the CPU the volume comes from compiled kernels (:mod:`evstereo.models.ops.correlation_cpu`,
about 10x faster forward and backward than the slice-by-slice formulation, which serves every
other case and is what they are tested against).
"""

from __future__ import annotations

import torch

from evstereo.models.ops import correlation_cpu
from evstereo.models.ops.compiled import kernels_apply


def correlation_volume(left: torch.Tensor, right: torch.Tensor, num_disparities: int) -> torch.Tensor:
    """Eq. 16: ``C(d, y, x) = mean_c left(c, y, x) * right(c, y, x - d)``, zero where ``x < d``.

    Args:
        left, right: (B, C, H, W) features.
        num_disparities: D, candidates 0 .. D - 1.

    Returns:
        (B, D, H, W) (channels-last in memory when computed by the CPU kernels).
    """
    if kernels_apply(left, right) and left.dtype == right.dtype:
        return _CompiledCorrelation.apply(left, right, num_disparities)
    return sliced_correlation_volume(left, right, num_disparities)


def sliced_correlation_volume(left: torch.Tensor, right: torch.Tensor, num_disparities: int) -> torch.Tensor:
    """:func:`correlation_volume` in plain PyTorch, one slice product per candidate: (B, D, H, W)."""
    b, _, h, w = left.shape
    volume = left.new_zeros(b, num_disparities, h, w)
    volume[:, 0] = (left * right).mean(dim=1)
    for d in range(1, min(num_disparities, w)):
        volume[:, d, :, d:] = (left[..., d:] * right[..., :-d]).mean(dim=1)
    return volume


def correlation_pyramid(
    left: list[torch.Tensor], right: list[torch.Tensor], num_disparities: list[int]
) -> list[torch.Tensor]:
    """One :func:`correlation_volume` per scale: lists of (B, C, H_s, W_s) -> list of (B, D_s, H_s, W_s)."""
    return [correlation_volume(lf, rf, d) for lf, rf, d in zip(left, right, num_disparities)]


class _CompiledCorrelation(torch.autograd.Function):
    """(B, C, H, W) left and right -> (B, D, H, W), by the numba kernels on channel-last copies."""

    @staticmethod
    def forward(ctx, left, right, num_disparities):
        left, right = (x.detach().permute(0, 2, 3, 1).contiguous() for x in (left, right))
        ctx.save_for_backward(left, right)
        return correlation_cpu.forward(left, right, num_disparities).permute(0, 3, 1, 2)

    @staticmethod
    def backward(ctx, grad):
        left, right = ctx.saved_tensors
        grads = correlation_cpu.backward(left, right, grad.permute(0, 2, 3, 1))
        return *(g.permute(0, 3, 1, 2) for g in grads), None
