"""Edge-aware aggregation (EAA, paper Eq. 3-9): a UNet that weighs the L channels of the MES.

Encoder: two full-resolution conv blocks, then three down blocks (2x2 average pooling and three
conv blocks each), widths ``c, c, 2c, 4c, 8c`` (Concentration Net). Decoder: three up blocks, each
``bilinear x2 -> modulate -> conv -> concatenate the skip -> conv -> conv``. With ``use_motion`` the
modulation is SPADE driven by the motion confidence map (Eq. 6-7): BatchNorm without affine
parameters, then ``* (1 + gamma(M)) + beta(M)`` with ``gamma, beta`` convolutions of a ReLU
convolution of ``M`` resized by nearest neighbour. Without it (the "w/o EAA" ablation, Concentration
Net's soft attention) the modulation is a plain BatchNorm with affine parameters and ``M`` is not
used. A 1x1 convolution and a softmax over the L channels give the weights ``W`` (Eq. 8), and
``E_EAA = sum_l W_l * V_l`` (Eq. 9).

The conv blocks are conv 3x3 + BatchNorm + LeakyReLU(0.1), as in the Concentration Net code.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.models.layers import conv_bn_act
from evstereo.models.ops import softmax_sum_cpu
from evstereo.models.ops.compiled import kernels_apply

NEGATIVE_SLOPE = 0.1
#: Three 2x2 poolings: the input size must be a multiple of this.
SIZE_MULTIPLE = 8


class SpadeModulation(nn.Module):
    """SPADE (Eq. 7): (B, C, H, W) features and (B, 1, H0, W0) motion map -> (B, C, H, W)."""

    def __init__(self, channels: int, hidden: int):
        super().__init__()
        self.norm = nn.BatchNorm2d(channels, affine=False)
        self.shared = nn.Sequential(nn.Conv2d(1, hidden, 3, padding=1), nn.ReLU(inplace=True))
        self.gamma_beta = nn.Conv2d(hidden, 2 * channels, 3, padding=1)  # the two convolutions in one call

    def forward(self, x: torch.Tensor, motion: torch.Tensor) -> torch.Tensor:
        motion = F.interpolate(motion, size=x.shape[-2:], mode="nearest")
        gamma, beta = self.gamma_beta(self.shared(motion)).chunk(2, dim=1)
        return torch.addcmul(beta, self.norm(x), 1 + gamma)


class BatchNormModulation(nn.Module):
    """The unmodulated variant: BatchNorm with affine parameters; the motion map is ignored."""

    def __init__(self, channels: int):
        super().__init__()
        self.norm = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor, motion: torch.Tensor | None) -> torch.Tensor:
        return self.norm(x)


class DownBlock(nn.Module):
    """2x2 average pooling and three conv blocks: (B, C_in, H, W) -> (B, C_out, H/2, W/2)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.convs = nn.Sequential(
            conv_bn_act(in_channels, out_channels, negative_slope=NEGATIVE_SLOPE),
            conv_bn_act(out_channels, out_channels, negative_slope=NEGATIVE_SLOPE),
            conv_bn_act(out_channels, out_channels, negative_slope=NEGATIVE_SLOPE),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.convs(F.avg_pool2d(x, 2))


class UpBlock(nn.Module):
    """Eq. 6: (B, C_in, H, W), skip (B, C_out, 2H, 2W), motion -> (B, C_out, 2H, 2W)."""

    def __init__(self, in_channels: int, out_channels: int, spade_hidden: int | None):
        super().__init__()
        self.modulation = (
            SpadeModulation(in_channels, spade_hidden) if spade_hidden else BatchNormModulation(in_channels)
        )
        self.reduce = conv_bn_act(in_channels, out_channels, negative_slope=NEGATIVE_SLOPE)
        self.fuse = nn.Sequential(
            conv_bn_act(2 * out_channels, out_channels, negative_slope=NEGATIVE_SLOPE),
            conv_bn_act(out_channels, out_channels, negative_slope=NEGATIVE_SLOPE),
        )

    def forward(self, x: torch.Tensor, skip: torch.Tensor, motion: torch.Tensor | None) -> torch.Tensor:
        x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
        x = self.reduce(self.modulation(x, motion))
        return self.fuse(torch.cat((skip, x), dim=1))


class EdgeAwareAggregation(nn.Module):
    """MES (B, L, H, W) and motion map (B, 1, H, W) -> E_EAA (B, 1, H, W); H, W multiples of 8.

    Args:
        num_channels: L, the MES channels.
        base_channels: width of the full-resolution blocks (32 in the paper).
        spade_hidden: hidden width of the SPADE motion branch; ``None`` builds the unmodulated
            variant (no motion input).
    """

    def __init__(self, num_channels: int, base_channels: int, spade_hidden: int | None):
        super().__init__()
        c = base_channels
        self.uses_motion = spade_hidden is not None
        self.stem = nn.Sequential(
            conv_bn_act(num_channels, c, negative_slope=NEGATIVE_SLOPE),
            conv_bn_act(c, c, negative_slope=NEGATIVE_SLOPE),
        )
        self.down = nn.ModuleList([DownBlock(c, 2 * c), DownBlock(2 * c, 4 * c), DownBlock(4 * c, 8 * c)])
        self.up = nn.ModuleList(
            [
                UpBlock(8 * c, 4 * c, spade_hidden),
                UpBlock(4 * c, 2 * c, spade_hidden),
                UpBlock(2 * c, c, spade_hidden),
            ]
        )
        self.to_weights = nn.Conv2d(c, num_channels, 1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, a=NEGATIVE_SLOPE, mode="fan_out", nonlinearity="leaky_relu")

    def channel_logits(self, mes: torch.Tensor, motion: torch.Tensor | None) -> torch.Tensor:
        """The logits of W (Eq. 8): (B, L, H, W)."""
        if mes.shape[-2] % SIZE_MULTIPLE or mes.shape[-1] % SIZE_MULTIPLE:
            raise ValueError(
                f"EAA input {tuple(mes.shape[-2:])} is not a multiple of {SIZE_MULTIPLE}; pad it first"
            )
        motion = motion if self.uses_motion else None
        skips = [self.stem(mes)]
        for block in self.down:
            skips.append(block(skips[-1]))
        x = skips.pop()
        for block in self.up:
            x = block(x, skips.pop(), motion)
        return self.to_weights(x)

    def channel_weights(self, mes: torch.Tensor, motion: torch.Tensor | None) -> torch.Tensor:
        """W of Eq. 8: (B, L, H, W), softmax over L."""
        return torch.softmax(self.channel_logits(mes, motion), dim=1)

    def forward(self, mes: torch.Tensor, motion: torch.Tensor | None) -> torch.Tensor:
        return softmax_weighted_sum(self.channel_logits(mes, motion), mes)


def softmax_weighted_sum(logits: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``(softmax(logits, dim=1) * values).sum(1, keepdim=True)``: (B, L, H, W) twice -> (B, 1, H, W).

    Without gradients, on eager CPU tensors, one compiled pass over the pixels
    (:mod:`~evstereo.models.ops.softmax_sum_cpu`; 3x faster at 480x640); else PyTorch's ops.
    """
    needs_grad = torch.is_grad_enabled() and (logits.requires_grad or values.requires_grad)
    if needs_grad or torch.compiler.is_compiling() or not kernels_apply(logits, values):
        return (torch.softmax(logits, dim=1) * values).sum(dim=1, keepdim=True)
    total = softmax_sum_cpu.softmax_weighted_sum(logits.permute(0, 2, 3, 1), values.permute(0, 2, 3, 1))
    return total.unsqueeze(1)
