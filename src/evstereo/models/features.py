"""AANet feature extractor and feature pyramid network: E_EAA -> features at 1/3, 1/6, 1/12.

Stem: 7x7 convolution with stride 3, BatchNorm, ReLU. Three bottleneck stages (expansion 4) of
``blocks`` blocks with planes ``c, 2c, 4c``, the last two starting with stride 2; the blocks of the
last stage use a modulated deformable 3x3 convolution (dilation 2, deformable groups 2), as in
AANet. The FPN turns the three stages (``4c, 8c, 16c`` channels) into ``fpn_channels`` each: 1x1
laterals, a top-down path of nearest-neighbour upsampling and addition, then 3x3 conv + BN + ReLU.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.models.layers import Bottleneck

EXPANSION = 4
DEFORMABLE_DILATION = 2


class FeatureExtractor(nn.Module):
    """(B, C_img, H, W) -> [(B, F, H/3, W/3), (B, F, H/6, W/6), (B, F, H/12, W/12)]; H, W multiples of 12.

    Args:
        in_channels: image channels (1 for E_EAA).
        base_channels: ``c``, the planes of the first stage (32 in AANet).
        blocks: bottleneck blocks per stage ((3, 4, 6) in AANet).
        fpn_channels: ``F``, channels of every output level (128 in AANet).
        deformable_groups: offset groups of the deformable convolutions of the last stage.
    """

    def __init__(
        self,
        in_channels: int,
        base_channels: int,
        blocks: tuple[int, int, int],
        fpn_channels: int,
        deformable_groups: int,
    ):
        super().__init__()
        c = base_channels
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, c, 7, stride=3, padding=3, bias=False),
            nn.BatchNorm2d(c),
            nn.ReLU(inplace=True),
        )
        stage_channels = []
        stages = []
        in_ch = c
        for index, (planes, count) in enumerate(zip((c, 2 * c, 4 * c), blocks)):
            out_ch = planes * EXPANSION
            deformable = index == 2
            layers = []
            for block in range(count):
                layers.append(
                    Bottleneck(
                        in_ch if block == 0 else out_ch,
                        planes,
                        out_ch,
                        stride=2 if index > 0 and block == 0 else 1,
                        deformable=deformable,
                        dilation=DEFORMABLE_DILATION if deformable else 1,
                        deformable_groups=deformable_groups,
                        zero_init_residual=True,
                    )
                )
            stages.append(nn.Sequential(*layers))
            stage_channels.append(out_ch)
            in_ch = out_ch
        self.stages = nn.ModuleList(stages)
        nn.init.kaiming_normal_(self.stem[0].weight, mode="fan_out", nonlinearity="relu")
        self.fpn = FeaturePyramid(stage_channels, fpn_channels)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        if image.shape[-2] % 12 or image.shape[-1] % 12:
            raise ValueError(f"feature input {tuple(image.shape[-2:])} is not a multiple of 12; pad it first")
        x = self.stem(image)
        levels = []
        for stage in self.stages:
            x = stage(x)
            levels.append(x)
        return self.fpn(levels)


class FeaturePyramid(nn.Module):
    """FPN: three levels, fine to coarse, (B, C_i, H_i, W_i) with H_i = 2 H_{i+1} -> (B, F, H_i, W_i) each."""

    def __init__(self, in_channels: list[int], out_channels: int):
        super().__init__()
        self.lateral = nn.ModuleList(nn.Conv2d(c, out_channels, 1) for c in in_channels)
        self.output = nn.ModuleList(
            nn.Sequential(
                nn.Conv2d(out_channels, out_channels, 3, padding=1),
                nn.BatchNorm2d(out_channels),
                nn.ReLU(inplace=True),
            )
            for _ in in_channels
        )
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, levels: list[torch.Tensor]) -> list[torch.Tensor]:
        merged = [lateral(x) for lateral, x in zip(self.lateral, levels)]
        for i in range(len(merged) - 1, 0, -1):
            merged[i - 1] = merged[i - 1] + F.interpolate(merged[i], scale_factor=2, mode="nearest")
        return [output(x) for output, x in zip(self.output, merged)]
