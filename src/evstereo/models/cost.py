"""Correlation cost volume pyramid (paper Eq. 16).

On the CPU the volume comes from compiled kernels (:mod:`evstereo.models.ops.correlation_cpu`,
about 10x faster forward and backward than the slice-by-slice formulation, which serves every
other case and is what they are tested against). The kernels are the operators
``evstereo::correlation`` and ``evstereo::correlation_backward`` (``torch.library``), so that
``torch.compile`` calls them as they are instead of breaking its graph.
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
        return _correlation(left, right, num_disparities)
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


def _channels_last_empty(like: torch.Tensor, channels: int) -> torch.Tensor:
    """An empty (B, channels, H, W) tensor like ``like`` (B, C, H, W), channel-last in memory."""
    b, _, h, w = like.shape
    return like.new_empty((b, h, w, channels)).permute(0, 3, 1, 2)


@torch.library.custom_op("evstereo::correlation", mutates_args=())
def _correlation(left: torch.Tensor, right: torch.Tensor, num_disparities: int) -> torch.Tensor:
    """(B, C, H, W) left and right -> (B, D, H, W) channel-last in memory, by the numba kernel."""
    left, right = (x.detach().permute(0, 2, 3, 1).contiguous() for x in (left, right))
    return correlation_cpu.forward(left, right, num_disparities).permute(0, 3, 1, 2)


@_correlation.register_fake
def _(left, right, num_disparities):
    return _channels_last_empty(left, num_disparities)


@torch.library.custom_op("evstereo::correlation_backward", mutates_args=())
def _correlation_backward(
    left: torch.Tensor, right: torch.Tensor, grad: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The gradients of :func:`_correlation` for ``grad`` (B, D, H, W): left and right (B, C, H, W)."""
    left, right = (x.detach().permute(0, 2, 3, 1).contiguous() for x in (left, right))
    grads = correlation_cpu.backward(left, right, grad.detach().permute(0, 2, 3, 1))
    return tuple(g.permute(0, 3, 1, 2) for g in grads)


@_correlation_backward.register_fake
def _(left, right, grad):
    return _channels_last_empty(left, left.shape[1]), _channels_last_empty(right, right.shape[1])


def _correlation_setup(ctx, inputs, output):
    ctx.save_for_backward(inputs[0], inputs[1])


def _correlation_grad(ctx, grad):
    return *_correlation_backward(*ctx.saved_tensors, grad), None


_correlation.register_autograd(_correlation_grad, setup_context=_correlation_setup)
