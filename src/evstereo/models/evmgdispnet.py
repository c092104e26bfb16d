"""EV-MGDispNet: EAA -> features -> MGA -> correlation pyramid -> ISA/CSA -> disparity -> refinement."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.models.aggregation import AdaptiveAggregation
from evstereo.models.config import ModelConfig
from evstereo.models.cost import correlation_pyramid
from evstereo.models.disparity import estimator
from evstereo.models.eaa import EdgeAwareAggregation
from evstereo.models.features import FeatureExtractor
from evstereo.models.hints import HintCostModulation, batch_hints, hallucinate, pad_hints
from evstereo.models.mga import MotionGuidedAttention, MultiScaleDeformableAttention
from evstereo.models.ops import ModulatedDeformConv2d
from evstereo.models.refinement import ConvexUpsampling, StereoDRNetRefinement
from evstereo.padding import Padding, padding_for, unpad

#: Convolutions run channels-last (oneDNN on CPU and cuDNN on GPU then skip a layout conversion per
#: call): the weights are stored so and the inputs converted once.
CHANNELS_LAST = torch.channels_last
#: Strides of the five predictions, coarse to fine: three cost scales, then two refinements.
PYRAMID_STRIDES = (12, 6, 3, 2, 1)
COST_STRIDES = (3, 6, 12)


def stack_padded(left: torch.Tensor, right: torch.Tensor, padding: Padding) -> torch.Tensor:
    """Left and right (B, C, H, W) as one channels-last batch (2B, C, H + bottom, W + right), zero-padded
    at the bottom and right: ``torch.cat`` then ``F.pad`` then a layout change, in one pass.

    Raises:
        ValueError: the two differ in shape, or are not of the size ``padding`` was made for.
    """
    if left.shape != right.shape:
        raise ValueError(f"left input is {tuple(left.shape)}, right is {tuple(right.shape)}")
    b, c, height, width = left.shape
    if (height, width) != (padding.height, padding.width):
        raise ValueError(
            f"input is {height}x{width}, its padding was made for {padding.height}x{padding.width}"
        )
    out = torch.empty(
        (2 * b, c, height + padding.bottom, width + padding.right),
        dtype=left.dtype,
        device=left.device,
        memory_format=CHANNELS_LAST,
    )
    out[:, :, height:].zero_()
    out[:, :, :height, width:].zero_()
    out[:b, :, :height, :width].copy_(left)
    out[b:, :, :height, :width].copy_(right)
    return out


class EVMGDispNet(nn.Module):
    """The network of the paper, one code path for every ablation of its Table 2.

    ``forward(batch)`` reads ``left_mes``, ``right_mes`` (B, L, H, W) and ``left_motion``,
    ``right_motion`` (B, 1, H, W) in [0, 1] and, for a model that reads hints
    (``config.uses_hints``), optionally ``hint_disparity`` (B, 1, H, W) pixels and
    ``hint_confidence`` (B, 1, H, W) in [0, 1] (0: no hint; :mod:`evstereo.models.hints`), for any
    H, W (inputs are zero-padded at the bottom and right to :attr:`size_multiple` and outputs
    cropped back) and returns a dict:

    - ``disparity`` (B, 1, H, W): full-resolution disparity in pixels (read from the costs by
      ``config.disparity_head``, or in eval mode by ``config.inference`` when it is set);
    - ``eaa_left``, ``eaa_right`` (B, 1, H, W): the aggregated event frames E_EAA;
    - in training mode also ``pyramid``: the five predictions, coarse to fine, each (B, 1, h_s, w_s)
      at its own resolution and in pixels of that resolution, cropped to ``ceil(H / s) x ceil(W / s)``,
      and ``pyramid_strides``: their strides ``s`` (12, 6, 3, 2, 1) for the loss to upsample them;
      and ``costs``: the three aggregated cost volumes, coarse to fine, (B, D_s, h_s, w_s) at the
      strides 12, 6, 3, candidate ``d`` meaning ``d`` pixels of that resolution, cropped as ``pyramid``.

    Left and right views go through the shared-weight stages (EAA, features, MGA) as one batch of 2B.
    """

    #: Inputs are padded to a multiple of this: three 2x2 poolings in EAA, stride 3 then two
    #: stride-2 stages in the feature extractor.
    size_multiple = 24
    pyramid_strides = PYRAMID_STRIDES

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        config = (config or ModelConfig()).resolved()
        self.config = config
        self.eaa = EdgeAwareAggregation(
            config.num_channels, config.eaa_channels, config.eaa_spade_hidden if config.use_eaa else None
        )
        self.features = FeatureExtractor(
            1, config.feature_channels, config.feature_blocks, config.fpn_channels, config.deformable_groups
        )
        self.mga = (
            MotionGuidedAttention(
                config.fpn_channels,
                config.mga_layers,
                config.mga_heads,
                config.mga_points,
                config.mga_ffn_channels,
                config.mga_dropout,
                checkpoint_layers=config.checkpoint_mga,
            )
            if config.use_mga
            else None
        )
        candidates = config.max_disparity // COST_STRIDES[0]
        self.num_disparities = [candidates, candidates // 2, candidates // 4]
        self.aggregation = AdaptiveAggregation(
            candidates,
            config.aggregation_fusions,
            config.aggregation_deformable_fusions,
            config.deformable_groups,
        )
        self.hint_modulation = (
            HintCostModulation(COST_STRIDES, config.hint_gain, config.hint_width)
            if config.hint_cost
            else None
        )
        self.refinement = nn.ModuleList(
            StereoDRNetRefinement(1, config.refinement_channels, hint_inputs=bool(config.hint_refinement))
            for _ in range(2)
        )
        self.upsampling = (
            ConvexUpsampling(config.refinement_channels, 2) if config.upsampling == "convex" else None
        )
        self.to(memory_format=CHANNELS_LAST)

    def offset_parameters(self) -> list[nn.Parameter]:
        """The parameters that predict where to sample: the offset/mask convolution of every
        deformable convolution and the sampling-offset projection of every MGA attention layer
        (the layers AANet and Deformable DETR train at a tenth of the learning rate)."""
        parameters = []
        for module in self.modules():
            if isinstance(module, ModulatedDeformConv2d):
                parameters += list(module.offset_mask.parameters())
            elif isinstance(module, MultiScaleDeformableAttention):
                parameters += list(module.sampling_offsets.parameters())
        return parameters

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        left_mes, right_mes = batch["left_mes"], batch["right_mes"]
        b, _, height, width = left_mes.shape
        padding = padding_for(height, width, self.size_multiple)
        mes = stack_padded(left_mes, right_mes, padding)
        motion = None
        if self.config.use_eaa or self.config.use_mga:
            motion = stack_padded(batch["left_motion"], batch["right_motion"], padding)
        hints = batch_hints(batch, self.config.uses_hints)
        if hints is not None:
            hints = pad_hints(hints, padding.bottom, padding.right)
            if self.config.hint_hallucination:
                mes, motion = hallucinate(mes, motion, hints, self.config.hallucination_radius)
                mes = mes.contiguous(memory_format=CHANNELS_LAST)
                motion = None if motion is None else motion.contiguous(memory_format=CHANNELS_LAST)

        frames = self.eaa(mes, motion)
        features = self.features(frames)
        if self.mga is not None:
            features = self.mga(features, motion)
        left_frame, right_frame = frames.split(b)
        costs = correlation_pyramid(
            [f[:b] for f in features], [f[b:] for f in features], self.num_disparities
        )
        if self.hint_modulation is not None and hints is not None:
            costs = self.hint_modulation(costs, hints)
        aggregated = self.aggregation(costs)

        estimate = estimator(
            self.config.disparity_head if self.training else self.config.inference, self.config.local_radius
        )
        pyramid = [estimate(volume) for volume in reversed(aggregated)]
        half = [
            F.interpolate(x, scale_factor=0.5, mode="bilinear", align_corners=False) for x in frames.split(b)
        ]
        if self.upsampling is None:
            pyramid.append(self.refinement[0](pyramid[-1], half[0], half[1], hints))
            full = pyramid[-1]
        else:
            refined, hidden = self.refinement[0](pyramid[-1], half[0], half[1], hints, return_features=True)
            pyramid.append(refined)
            full = self.upsampling(refined, hidden)
        pyramid.append(self.refinement[1](full, left_frame, right_frame, hints))

        outputs = {
            "disparity": unpad(pyramid[-1], padding),
            "eaa_left": unpad(left_frame, padding),
            "eaa_right": unpad(right_frame, padding),
        }
        if self.training:
            outputs["costs"] = [
                x[..., : -(-height // s), : -(-width // s)]
                for x, s in zip(reversed(aggregated), self.pyramid_strides)
            ]
            outputs["pyramid"] = [
                x[..., : -(-height // s), : -(-width // s)] for x, s in zip(pyramid, self.pyramid_strides)
            ]
            outputs["pyramid_strides"] = self.pyramid_strides
        return outputs
