"""StereoDRNet disparity refinement (as used by AANet) at one resolution."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.models.layers import activation, conv_bn_act
from evstereo.models.warp import warp_right_to_left

NEGATIVE_SLOPE = 0.2
DILATIONS = (1, 2, 4, 8, 1, 1)


class DilatedResidualBlock(nn.Module):
    """Two dilated 3x3 conv + BN with LeakyReLU and an identity shortcut: (B, C, H, W) -> same."""

    def __init__(self, channels: int, dilation: int):
        super().__init__()
        self.branch = nn.Sequential(
            conv_bn_act(channels, channels, dilation=dilation, negative_slope=NEGATIVE_SLOPE),
            nn.Conv2d(channels, channels, 3, padding=dilation, dilation=dilation, bias=False),
            nn.BatchNorm2d(channels),
        )
        self.act = activation(NEGATIVE_SLOPE)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(x + self.branch(x))


class StereoDRNetRefinement(nn.Module):
    """Upsample a coarse disparity to the images' size and add a learned residual.

    Inputs: the photometric error (right image warped by the upsampled disparity, minus the left)
    with the left image, and the disparity itself, each through a conv block of half the width;
    six dilated residual blocks (dilations 1, 2, 4, 8, 1, 1); a 3x3 convolution to the residual;
    ReLU of disparity plus residual.

    Shapes: disparity (B, 1, h, w) in pixels of its own resolution, left and right (B, C, H, W)
    -> (B, 1, H, W) in pixels of the images.
    """

    def __init__(self, image_channels: int, channels: int):
        super().__init__()
        self.image_branch = conv_bn_act(2 * image_channels, channels // 2, negative_slope=NEGATIVE_SLOPE)
        self.disparity_branch = conv_bn_act(1, channels // 2, negative_slope=NEGATIVE_SLOPE)
        self.blocks = nn.Sequential(*(DilatedResidualBlock(channels, d) for d in DILATIONS))
        self.to_residual = nn.Conv2d(channels, 1, 3, padding=1)

    def forward(self, disparity: torch.Tensor, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        if disparity.shape[-2:] != left.shape[-2:]:
            scale = left.shape[-1] / disparity.shape[-1]
            disparity = (
                F.interpolate(disparity, size=left.shape[-2:], mode="bilinear", align_corners=False) * scale
            )
        warped, _ = warp_right_to_left(right, disparity)
        features = torch.cat(
            (self.image_branch(torch.cat((warped - left, left), dim=1)), self.disparity_branch(disparity)),
            dim=1,
        )
        return F.relu(disparity + self.to_residual(self.blocks(features)))
