"""Training-mode BatchNorm followed by an optional (leaky) ReLU, in one call.

:func:`batch_norm_act` is ``act(F.batch_norm(x, ..., training=True))``: batch statistics, running
statistics updated in place as ``nn.BatchNorm2d`` does. Eager channels-last CPU inputs go to the
compiled kernels of :mod:`batch_norm_cpu` (2-3x faster forward and backward than PyTorch's for
the 4-32 channels of the demo model, where its channels-last kernel is slow); everything else to
PyTorch. Both are tested equal.
"""

from __future__ import annotations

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
        kernels = batch_norm_cpu
        channels = x.shape[1]
        count = x.numel() // channels
        width = kernels.tile_width(channels, count)
        rows = kernels.rows(x, width)
        shift = x.detach()[0, :, 0, 0].double()
        sum1, sum2 = kernels.channel_sums(rows, kernels.tiled(shift, width, x.dtype), channels)
        shifted_mean = torch.from_numpy(sum1) / count
        var = (torch.from_numpy(sum2) / count - shifted_mean.square()).clamp_(min=0)
        mean = shift + shifted_mean
        inverse_std = (var + eps).rsqrt()
        gamma = weight.detach().double() if weight is not None else torch.ones_like(mean)
        beta = bias.detach().double() if bias is not None else torch.zeros_like(mean)
        out = torch.empty_like(x, memory_format=torch.channels_last)

        def tile(values):
            return kernels.tiled(values, width, x.dtype)

        kernels.normalise(
            rows, tile(mean), tile(gamma * inverse_std), tile(beta), slope, kernels.rows(out, width)
        )
        if running_mean is not None:
            with torch.no_grad():
                running_mean.mul_(1 - momentum).add_(mean.to(running_mean.dtype), alpha=momentum)
                unbiased = var * (count / (count - 1))
                running_var.mul_(1 - momentum).add_(unbiased.to(running_var.dtype), alpha=momentum)
        # Without an activation the output is not needed (and later in-place ops may change it).
        ctx.save_for_backward(x, out if slope != 1 else None)
        ctx.constants = mean, inverse_std, gamma, width, slope
        ctx.affine = weight is not None, bias is not None
        return out

    @staticmethod
    def backward(ctx, grad):
        kernels = batch_norm_cpu
        x, out = ctx.saved_tensors
        out = x if out is None else out  # only its sign is read, and only when there is an activation
        mean, inverse_std, gamma, width, slope = ctx.constants
        channels = x.shape[1]
        count = x.numel() // channels
        grad = grad.contiguous(memory_format=torch.channels_last)

        def tile(values):
            return kernels.tiled(values, width, x.dtype)

        x_rows, out_rows, grad_rows = (kernels.rows(t, width) for t in (x, out, grad))
        sum_grad, sum_grad_x = (
            torch.from_numpy(s)
            for s in kernels.gradient_sums(grad_rows, out_rows, x_rows, tile(mean), slope, channels)
        )
        a = gamma * inverse_std
        b = -a * inverse_std.square() * sum_grad_x / count
        k = -a * sum_grad / count
        grad_x = torch.empty_like(x, memory_format=torch.channels_last)
        kernels.input_gradient(
            grad_rows,
            out_rows,
            x_rows,
            tile(mean),
            slope,
            tile(a),
            tile(b),
            tile(k),
            kernels.rows(grad_x, width),
        )
        weight_affine, bias_affine = ctx.affine
        grad_weight = (inverse_std * sum_grad_x).to(x.dtype) if weight_affine else None
        grad_bias = sum_grad.to(x.dtype) if bias_affine else None
        return grad_x, grad_weight, grad_bias, None, None, None, None, None
