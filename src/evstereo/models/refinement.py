"""StereoDRNet disparity refinement (as used by AANet) at one resolution."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.models.hints import refinement_hint_inputs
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
    ReLU of disparity plus residual. With ``hint_inputs`` the disparity branch also reads the hints
    at the images' resolution (:func:`~evstereo.models.hints.refinement_hint_inputs`: how far each
    hint is from the disparity, and its confidence; zeros without hints).

    Shapes: disparity (B, 1, h, w) in pixels of its own resolution, left and right (B, C, H, W),
    hints (B, 1, H', W') each with H' a multiple of H -> (B, 1, H, W) in pixels of the images; with
    ``return_features`` also the last hidden features (B, channels, H, W), for
    :class:`ConvexUpsampling`.
    """

    def __init__(self, image_channels: int, channels: int, hint_inputs: bool = False):
        super().__init__()
        self.hint_inputs = hint_inputs
        self.image_branch = conv_bn_act(2 * image_channels, channels // 2, negative_slope=NEGATIVE_SLOPE)
        self.disparity_branch = conv_bn_act(
            3 if hint_inputs else 1, channels // 2, negative_slope=NEGATIVE_SLOPE
        )
        self.blocks = nn.Sequential(*(DilatedResidualBlock(channels, d) for d in DILATIONS))
        self.to_residual = nn.Conv2d(channels, 1, 3, padding=1)

    def forward(
        self,
        disparity: torch.Tensor,
        left: torch.Tensor,
        right: torch.Tensor,
        hints: tuple[torch.Tensor, torch.Tensor] | None = None,
        return_features: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        if disparity.shape[-2:] != left.shape[-2:]:
            scale = left.shape[-1] / disparity.shape[-1]
            disparity = (
                F.interpolate(disparity, size=left.shape[-2:], mode="bilinear", align_corners=False) * scale
            )
        warped, _ = warp_right_to_left(right, disparity)
        disparity_input = disparity
        if self.hint_inputs:
            extra = (
                disparity.new_zeros(disparity.shape[0], 2, *disparity.shape[-2:])
                if hints is None
                else refinement_hint_inputs(disparity, hints)
            )
            disparity_input = torch.cat((disparity, extra), dim=1)
        features = torch.cat(
            (
                self.image_branch(torch.cat((warped - left, left), dim=1)),
                self.disparity_branch(disparity_input),
            ),
            dim=1,
        )
        hidden = self.blocks(features)
        refined = F.relu(disparity + self.to_residual(hidden))
        return (refined, hidden) if return_features else refined


class ConvexUpsampling(nn.Module):
    """RAFT's convex upsampling of a disparity map by an integer ``factor``, guided by features.

    Every fine pixel is a convex combination of the 3x3 coarse disparities around its coarse cell,
    with weights (a softmax over the nine) predicted from the coarse features: where a depth edge
    crosses the cell, the weights can take one side only, so the edge stays a step instead of
    becoming the ramp of a bilinear upsampling. Borders are replicated.

    Shapes: disparity (B, 1, h, w) in pixels of its resolution, features (B, C, h, w)
    -> (B, 1, factor * h, factor * w) in pixels of the fine resolution.
    """

    NEIGHBOURS = 9

    def __init__(self, channels: int, factor: int):
        super().__init__()
        self.factor = factor
        self.mask = nn.Sequential(
            conv_bn_act(channels, channels, negative_slope=NEGATIVE_SLOPE),
            nn.Conv2d(channels, self.NEIGHBOURS * factor * factor, 1),
        )

    def forward(self, disparity: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        b, _, h, w = disparity.shape
        f = self.factor
        weights = self.mask(features).view(b, self.NEIGHBOURS, f, f, h, w).float().softmax(dim=1)
        padded = F.pad(disparity.float() * f, (1, 1, 1, 1), mode="replicate")
        neighbours = F.unfold(padded, 3).view(b, self.NEIGHBOURS, 1, 1, h, w)
        fine = (weights * neighbours).sum(dim=1)
        return fine.permute(0, 3, 1, 4, 2).reshape(b, 1, h * f, w * f).to(disparity.dtype)
