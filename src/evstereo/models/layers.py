"""Small building blocks shared by several modules of the network."""

from __future__ import annotations

import torch
import torch.nn as nn

from evstereo.models.ops import ModulatedDeformConv2d
from evstereo.models.ops.batch_norm import batch_norm_act


def activation(negative_slope: float) -> nn.Module:
    """ReLU for slope 0, LeakyReLU otherwise."""
    return nn.ReLU(inplace=True) if negative_slope == 0 else nn.LeakyReLU(negative_slope, inplace=True)


class BatchNormAct2d(nn.BatchNorm2d):
    """``nn.BatchNorm2d`` and an optional activation (``negative_slope``: None none, 0 ReLU, else
    LeakyReLU) in one module, computed in one fused call in training (:func:`batch_norm_act`).

    Its parameters and buffers are exactly ``nn.BatchNorm2d``'s (the activation has none), so
    checkpoints do not tell the two apart. (B, C, H, W) -> (B, C, H, W).
    """

    def __init__(self, channels: int, negative_slope: float | None = None, affine: bool = True):
        super().__init__(channels, affine=affine)
        self.negative_slope = negative_slope

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training:
            y = super().forward(x)
            if self.negative_slope is None:
                return y
            return (
                torch.relu_(y)
                if self.negative_slope == 0
                else nn.functional.leaky_relu_(y, self.negative_slope)
            )
        self.num_batches_tracked.add_(1)
        momentum = 1.0 / float(self.num_batches_tracked) if self.momentum is None else self.momentum
        return batch_norm_act(
            x,
            self.weight,
            self.bias,
            self.running_mean,
            self.running_var,
            momentum,
            self.eps,
            self.negative_slope,
        )

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, negative_slope={self.negative_slope}"


def conv_bn_act(
    in_channels: int,
    out_channels: int,
    kernel_size: int = 3,
    stride: int = 1,
    dilation: int = 1,
    negative_slope: float = 0.2,
) -> nn.Sequential:
    """Conv (no bias, "same" padding) + BatchNorm + (Leaky)ReLU: (B, C_in, H, W) -> (B, C_out, H/s, W/s)."""
    return nn.Sequential(
        nn.Conv2d(
            in_channels,
            out_channels,
            kernel_size,
            stride=stride,
            padding=dilation * (kernel_size - 1) // 2,
            dilation=dilation,
            bias=False,
        ),
        BatchNormAct2d(out_channels, negative_slope),
    )


class Bottleneck(nn.Module):
    """ResNet bottleneck: 1x1 -> 3x3 (optionally modulated deformable) -> 1x1, BN, ReLU, residual.

    Used with expansion 4 in the feature extractor and without expansion (AANet's "simple
    bottleneck") for intra-scale cost aggregation. Plain convolutions start with Kaiming (fan-out)
    weights; the last BatchNorm of the branch starts at zero when ``zero_init_residual``, so the block
    starts as its shortcut.

    Shapes: (B, in_channels, H, W) -> (B, out_channels, H / stride, W / stride).
    """

    def __init__(
        self,
        in_channels: int,
        width: int,
        out_channels: int,
        stride: int = 1,
        deformable: bool = False,
        dilation: int = 1,
        deformable_groups: int = 1,
        zero_init_residual: bool = False,
    ):
        super().__init__()
        self.reduce = nn.Sequential(nn.Conv2d(in_channels, width, 1, bias=False), BatchNormAct2d(width, 0))
        if deformable:
            spatial = ModulatedDeformConv2d(
                width, width, 3, stride=stride, dilation=dilation, deformable_groups=deformable_groups
            )
        else:
            spatial = nn.Conv2d(
                width, width, 3, stride=stride, padding=dilation, dilation=dilation, bias=False
            )
        self.spatial = nn.Sequential(spatial, BatchNormAct2d(width, 0))
        self.expand = nn.Sequential(
            nn.Conv2d(width, out_channels, 1, bias=False), BatchNormAct2d(out_channels)
        )
        if zero_init_residual:
            nn.init.zeros_(self.expand[1].weight)
        self.shortcut = (
            nn.Identity()
            if stride == 1 and in_channels == out_channels
            else nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                BatchNormAct2d(out_channels),
            )
        )
        self.relu = nn.ReLU(inplace=True)
        plain_convs = [self.reduce[0], self.expand[0]]
        plain_convs += [] if deformable else [spatial]
        plain_convs += [] if isinstance(self.shortcut, nn.Identity) else [self.shortcut[0]]
        for conv in plain_convs:
            nn.init.kaiming_normal_(conv.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.spatial(self.reduce(x))  # each with its ReLU
        out = self.expand(out)
        return self.relu(out + self.shortcut(x))
