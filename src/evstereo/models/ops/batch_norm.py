"""Training-mode BatchNorm followed by an optional (leaky) ReLU, in one call.

:func:`batch_norm_act` is ``act(F.batch_norm(x, ..., training=True))``: batch statistics, running
statistics updated in place as ``nn.BatchNorm2d`` does. Eager channels-last CPU inputs go to the
compiled kernels of :mod:`batch_norm_cpu` (2-3x faster forward and backward than PyTorch's for
the 4-32 channels of the demo model, where its channels-last kernel is slow); everything else to
PyTorch. Both are tested equal.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from evstereo.models.ops import batch_norm_cpu
from evstereo.models.ops.compiled import kernels_apply


def batch_norm_act(
    x: torch.Tensor,
    weight: torch.Tensor | None,
    bias: torch.Tensor | None,
    running_mean: torch.Tensor | None,
    running_var: torch.Tensor | None,
    momentum: float,
    eps: float,
    negative_slope: float | None,
) -> torch.Tensor:
    """``act(BatchNorm(x))`` with batch statistics: (N, C, H, W) -> (N, C, H, W).

    Args:
        weight, bias: (C,) affine parameters, or None (1 and 0).
        running_mean, running_var: (C,) buffers updated in place (``var`` unbiased), or None.
        momentum: weight of the batch in the running statistics.
        negative_slope: ``None`` for no activation, 0 for ReLU, else LeakyReLU's slope.
    """
    if (
        kernels_apply(x)
        and x.dim() == 4
        and x.is_contiguous(memory_format=torch.channels_last)
        and x.shape[0] * x.shape[2] * x.shape[3] > 1
    ):
        slope = 1.0 if negative_slope is None else float(negative_slope)
        return _CompiledBatchNormAct.apply(x, weight, bias, running_mean, running_var, momentum, eps, slope)
    y = F.batch_norm(x, running_mean, running_var, weight, bias, True, momentum, eps)
    if negative_slope is None:
        return y
    return F.relu_(y) if negative_slope == 0 else F.leaky_relu_(y, negative_slope)


class _CompiledBatchNormAct(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, weight, bias, running_mean, running_var, momentum, eps, slope):
        channels = x.shape[1]
        width = batch_norm_cpu.tile_width(channels, x.numel() // channels)
        out = torch.empty_like(x, memory_format=torch.channels_last)
        gamma = weight.detach().numpy() if weight is not None else np.ones(channels, np.float64)
        beta = bias.detach().numpy() if bias is not None else np.zeros(channels, np.float64)
        track = running_mean is not None
        mean, inverse_std = batch_norm_cpu.forward(
            batch_norm_cpu.rows(x, width),
            batch_norm_cpu.rows(out, width),
            gamma,
            beta,
            running_mean.numpy() if track else None,
            running_var.numpy() if track else None,
            momentum,
            eps,
            slope,
        )
        # Without an activation the output is not needed (and later in-place ops may change it).
        ctx.save_for_backward(x, out if slope != 1 else None)
        ctx.constants = mean, inverse_std, gamma, width, slope
        ctx.affine = weight is not None, bias is not None
        return out

    @staticmethod
    def backward(ctx, grad):
        x, out = ctx.saved_tensors
        out = x if out is None else out  # only its sign is read, and only when there is an activation
        mean, inverse_std, gamma, width, slope = ctx.constants
        grad = grad.contiguous(memory_format=torch.channels_last)
        grad_x = torch.empty_like(x, memory_format=torch.channels_last)
        sum_grad, sum_grad_x = batch_norm_cpu.backward(
            *(batch_norm_cpu.rows(t, width) for t in (grad, out, x)),
            mean,
            inverse_std,
            gamma,
            slope,
            batch_norm_cpu.rows(grad_x, width),
        )
        weight_affine, bias_affine = ctx.affine
        grad_weight = torch.from_numpy(inverse_std * sum_grad_x).to(x.dtype) if weight_affine else None
        grad_bias = torch.from_numpy(sum_grad).to(x.dtype) if bias_affine else None
        return grad_x, grad_weight, grad_bias, None, None, None, None, None
