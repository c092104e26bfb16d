"""Batch normalisation over the whole batch of every DDP process (SyncBatchNorm), on any device.

Under DDP each process normalises over its share of the batch only: with the paper's 16 samples on
4 GPUs plain BatchNorm sees 4 at a time. The Concentration Net code converts the model with
``torch.nn.SyncBatchNorm.convert_sync_batchnorm``; :func:`convert_sync_batchnorm` does the same on
CUDA and, because PyTorch's SyncBatchNorm runs on GPUs only, uses :class:`ProcessGroupBatchNorm2d`
(plain PyTorch, any backend) on the CPU, so that CPU DDP (gloo) trains exactly as the GPU recipe.

:class:`ProcessGroupBatchNorm2d` sums every process's per-channel count and sum (one all-reduce),
then the squared deviations from that global mean (a second one, so no cancellation), through a
differentiable all-reduce: the gradients are those of one normalisation over the whole batch. Running
statistics are updated as :class:`torch.nn.BatchNorm2d` does over the whole batch (unbiased
variance), identically on every process. Outside training, or without a process group, it is a
plain :class:`~torch.nn.BatchNorm2d`; its state dict is the same, so checkpoints load into either.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
import torch.nn as nn


class _AllReduceSum(torch.autograd.Function):
    """Sum over the processes, differentiable: the gradient of every process's input is the sum
    of every process's output gradient."""

    @staticmethod
    def forward(ctx, tensor: torch.Tensor) -> torch.Tensor:
        tensor = tensor.clone()
        dist.all_reduce(tensor)
        return tensor

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> torch.Tensor:
        grad = grad.clone()
        dist.all_reduce(grad)
        return grad


class ProcessGroupBatchNorm2d(nn.BatchNorm2d):
    """:class:`torch.nn.BatchNorm2d` whose training statistics cover every process of the group.

    Shapes: (B, C, H, W) -> (B, C, H, W); ``B`` may differ between processes (even be 0 on some).
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (
            self.training and dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1
        ):
            return super().forward(x)
        self._check_input_dim(x)
        dims = (0, 2, 3)
        values = x.float()
        count = values.new_tensor([values.numel() // values.shape[1]])
        sums = _AllReduceSum.apply(torch.cat([count, values.sum(dims)]))
        total = sums[:1]
        if not bool(total > 0):
            raise ValueError("batch normalisation over an empty batch on every process")
        mean = sums[1:] / total
        centred = _AllReduceSum.apply(((values - mean.view(1, -1, 1, 1)) ** 2).sum(dims))
        if self.track_running_stats:
            self._update_running_stats(mean.detach(), centred.detach(), total.detach())
        scale = torch.rsqrt(centred / total + self.eps)
        shift = -mean * scale
        if self.affine:
            scale, shift = scale * self.weight, shift * self.weight + self.bias
        out = values * scale.view(1, -1, 1, 1) + shift.view(1, -1, 1, 1)
        return out.to(x.dtype)

    @torch.no_grad()
    def _update_running_stats(self, mean: torch.Tensor, centred: torch.Tensor, count: torch.Tensor) -> None:
        self.num_batches_tracked.add_(1)
        momentum = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
        unbiased = centred / (count - 1).clamp(min=1)
        self.running_mean.lerp_(mean.to(self.running_mean.dtype), momentum)
        self.running_var.lerp_(unbiased.to(self.running_var.dtype), momentum)


def convert_sync_batchnorm(module: nn.Module) -> nn.Module:
    """``module`` with every :class:`~torch.nn.BatchNorm2d` synchronised over the process group.

    On CUDA: PyTorch's :class:`torch.nn.SyncBatchNorm` (what the Concentration Net code uses);
    elsewhere: :class:`ProcessGroupBatchNorm2d`. Parameters, buffers and hyper-parameters are kept
    (the new layers share them), so call it before building the optimizer.
    """
    if next(module.parameters()).device.type == "cuda":
        return nn.SyncBatchNorm.convert_sync_batchnorm(module)
    return _convert_on_cpu(module)


def _convert_on_cpu(module: nn.Module) -> nn.Module:
    if type(module) is nn.BatchNorm2d:
        converted = ProcessGroupBatchNorm2d(
            module.num_features, module.eps, module.momentum, module.affine, module.track_running_stats
        )
        if module.affine:
            converted.weight, converted.bias = module.weight, module.bias
        if module.track_running_stats:
            converted.running_mean, converted.running_var = module.running_mean, module.running_var
            converted.num_batches_tracked = module.num_batches_tracked
        converted.train(module.training)
        return converted
    for name, child in module.named_children():
        module.add_module(name, _convert_on_cpu(child))
    return module
