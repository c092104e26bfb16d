"""Adaptive cost aggregation (AANet): intra-scale (ISA) and cross-scale (CSA, paper Eq. 17-18).

A stack of fusion stages over the three cost volumes (1/3, 1/6, 1/12; ``D, D/2, D/4`` candidate
channels). Each stage applies one bottleneck per scale (ISA; in the last stages a modulated
deformable 3x3 convolution with dilation 2 and 2 deformable groups), then builds every output scale
``k`` as the sum over input scales ``l`` of: the volume itself (``l = k``); ``k - l`` stride-2 3x3
convolutions (``l`` finer); a 1x1 convolution then bilinear upsampling (``l`` coarser; the 1x1
convolution comes first, as in the AANet code, which is cheaper than Eq. 18's order and equal
up to BatchNorm statistics). A 1x1 convolution per scale finishes.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.models.layers import Bottleneck

NEGATIVE_SLOPE = 0.2
DEFORMABLE_DILATION = 2


def _conv_bn(in_channels: int, out_channels: int, kernel_size: int, stride: int = 1) -> list[nn.Module]:
    return [
        nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding=kernel_size // 2, bias=False),
        nn.BatchNorm2d(out_channels),
    ]


def cross_scale_link(in_channels: int, out_channels: int, steps_down: int) -> nn.Module:
    """f_k of Eq. 18 from scale ``l`` to scale ``k = l + steps_down`` (negative: ``k`` is finer)."""
    if steps_down == 0:
        return nn.Identity()
    if steps_down < 0:
        return nn.Sequential(*_conv_bn(in_channels, out_channels, 1))
    layers: list[nn.Module] = []
    for _ in range(steps_down - 1):
        layers += [
            *_conv_bn(in_channels, in_channels, 3, stride=2),
            nn.LeakyReLU(NEGATIVE_SLOPE, inplace=True),
        ]
    layers += _conv_bn(in_channels, out_channels, 3, stride=2)
    return nn.Sequential(*layers)


class FusionStage(nn.Module):
    """ISA on each scale, then CSA: list of (B, D_s, H_s, W_s) -> the same shapes."""

    def __init__(self, channels: list[int], deformable: bool, deformable_groups: int):
        super().__init__()
        self.intra = nn.ModuleList(
            Bottleneck(
                c,
                c,
                c,
                deformable=deformable,
                dilation=DEFORMABLE_DILATION if deformable else 1,
                deformable_groups=deformable_groups,
            )
            for c in channels
        )
        self.cross = nn.ModuleList(
            nn.ModuleList(cross_scale_link(c_in, c_out, k - l) for l, c_in in enumerate(channels))
            for k, c_out in enumerate(channels)
        )
        self.relu = nn.LeakyReLU(NEGATIVE_SLOPE, inplace=True)

    def forward(self, volumes: list[torch.Tensor]) -> list[torch.Tensor]:
        volumes = [isa(v) for isa, v in zip(self.intra, volumes)]
        fused = []
        for k, links in enumerate(self.cross):
            contributions = []
            for l, link in enumerate(links):
                contribution = link(volumes[l])
                if l > k:
                    contribution = F.interpolate(
                        contribution, size=volumes[k].shape[-2:], mode="bilinear", align_corners=False
                    )
                contributions.append(contribution)
            fused.append(self.relu(sum(contributions[1:], start=contributions[0])))
        return fused


class AdaptiveAggregation(nn.Module):
    """Cost volumes [(B, D, H/3, W/3), (B, D/2, H/6, W/6), (B, D/4, H/12, W/12)] -> aggregated, same shapes.

    Args:
        num_disparities: D, candidates at 1/3.
        fusions: fusion stages (6 in AANet); the last ``deformable_fusions`` (3) use deformable ISA.
        deformable_groups: offset groups of the deformable convolutions.
    """

    def __init__(self, num_disparities: int, fusions: int, deformable_fusions: int, deformable_groups: int):
        super().__init__()
        channels = [num_disparities, num_disparities // 2, num_disparities // 4]
        self.stages = nn.Sequential(
            *(
                FusionStage(channels, i >= fusions - deformable_fusions, deformable_groups)
                for i in range(fusions)
            )
        )
        self.final = nn.ModuleList(nn.Conv2d(c, c, 1) for c in channels)

    def forward(self, volumes: list[torch.Tensor]) -> list[torch.Tensor]:
        volumes = self.stages(volumes)
        return [conv(v) for conv, v in zip(self.final, volumes)]
