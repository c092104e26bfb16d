"""Small building blocks shared by several modules of the network."""

from __future__ import annotations

import torch
import torch.nn as nn

from evstereo.models.ops import ModulatedDeformConv2d


def activation(negative_slope: float) -> nn.Module:
    """ReLU for slope 0, LeakyReLU otherwise."""
    return nn.ReLU(inplace=True) if negative_slope == 0 else nn.LeakyReLU(negative_slope, inplace=True)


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
        nn.BatchNorm2d(out_channels),
        activation(negative_slope),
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
        self.reduce = nn.Sequential(nn.Conv2d(in_channels, width, 1, bias=False), nn.BatchNorm2d(width))
        if deformable:
            spatial = ModulatedDeformConv2d(
                width, width, 3, stride=stride, dilation=dilation, deformable_groups=deformable_groups
            )
        else:
            spatial = nn.Conv2d(
                width, width, 3, stride=stride, padding=dilation, dilation=dilation, bias=False
            )
        self.spatial = nn.Sequential(spatial, nn.BatchNorm2d(width))
        self.expand = nn.Sequential(
            nn.Conv2d(width, out_channels, 1, bias=False), nn.BatchNorm2d(out_channels)
        )
        if zero_init_residual:
            nn.init.zeros_(self.expand[1].weight)
        self.shortcut = (
            nn.Identity()
            if stride == 1 and in_channels == out_channels
            else nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_channels),
            )
        )
        self.relu = nn.ReLU(inplace=True)
        plain_convs = [self.reduce[0], self.expand[0]]
        plain_convs += [] if deformable else [spatial]
        plain_convs += [] if isinstance(self.shortcut, nn.Identity) else [self.shortcut[0]]
        for conv in plain_convs:
            nn.init.kaiming_normal_(conv.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.reduce(x))
        out = self.relu(self.spatial(out))
        out = self.expand(out)
        return self.relu(out + self.shortcut(x))
