"""Hints inside the network: sparse disparities with a confidence, used three ways (each a config switch).

A frame's hints are two maps of the left view: ``hint_disparity`` (B, 1, H, W) in pixels and
``hint_confidence`` (B, 1, H, W) in [0, 1], 0 where there is no hint. They come from the rig's own
confident matches (:mod:`evstereo.proxy`), a LiDAR projected into the rectified left camera, or a
simulated LiDAR drawn from the ground truth. All-zero confidence is the unguided case, and every use
below is then the identity, so one trained model serves with and without hints.

* **Cost modulation** (Guided Stereo Matching, Poggi et al., CVPR 2019): at each cost scale the
  hints are pooled to the scale's grid (:func:`pool_hints`) and every candidate ``d`` of a hinted
  cell gets ``gain_s * c * exp(-(d - h)^2 / (2 w^2))`` added to its correlation before the cost
  aggregation, which spreads it to the cells around. The correlation of Eq. 16 is a similarity
  whose sign is free (a mean of feature products), so the Gaussian is added, as a bias of the
  similarity, rather than multiplied as the paper does on non-negative features: a multiplication
  would not lift a hinted candidate whose similarity is near zero (no texture: where hints matter
  most) and would push a negative one further down. ``gain_s`` is learned per scale, from
  ``hint_gain``.
* **Refinement inputs**: each StereoDRNet refinement also reads the hints at its resolution as
  ``c * (h - d)`` (how far the hint is from the disparity being refined) and ``c``.
* **Virtual stack hallucination** (Bartolomei et al., ECCV 2024): the same pattern is written into
  both cameras' event stacks at the hinted correspondences, left pixel ``(y, x)`` and right pixel
  ``(y, x - h)`` (a ``2 r + 1`` square around each), so that the matching itself finds them. The
  pattern is what a pixel with a recent event looks like in the MES (a polarity held by the first
  ``k`` channels), drawn from a hash of the hint's position so that it is the same on both sides
  and from one call to the next; its motion confidence is 1.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.errors import InvalidArgumentError
from evstereo.hint_keys import HINT_KEYS


def batch_hints(batch: dict, uses_hints: bool) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The batch's hints (disparity, confidence), each (B, 1, H, W) float32, or None without any.

    Raises:
        InvalidArgumentError: hints given to a model built without hint support, or only one of
            the two maps.
    """
    present = [key in batch for key in HINT_KEYS]
    if not any(present):
        return None
    if not all(present):
        missing = HINT_KEYS[present.index(False)]
        raise InvalidArgumentError(
            f"the batch has hints but no {missing!r}: give both {' and '.join(HINT_KEYS)}"
        )
    if not uses_hints:
        raise InvalidArgumentError(
            "hints were given to a model built without hint support (its config sets none of "
            "hint_cost, hint_refinement, hint_hallucination): run it without hints, or use a "
            "hint-trained model"
        )
    return batch["hint_disparity"].float(), batch["hint_confidence"].float()


def pad_hints(hints: tuple[torch.Tensor, torch.Tensor], bottom: int, right: int):
    """Both maps zero-padded at the bottom and right (no hint there)."""
    return tuple(F.pad(x, (0, right, 0, bottom)) for x in hints)


def pool_hints(
    disparity: torch.Tensor, confidence: torch.Tensor, stride: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The hints on a grid ``stride`` times coarser: in each ``stride x stride`` cell the most
    confident hint, its disparity in pixels of the coarse grid.

    One hint is picked rather than averaged, so that a cell across a depth edge keeps a disparity
    that exists. Shapes: (B, 1, H, W) each -> (B, 1, H / stride, W / stride) each (H, W multiples
    of ``stride``).
    """
    if stride == 1:
        return disparity, confidence
    pooled, index = F.max_pool2d(confidence, stride, stride, return_indices=True)
    picked = disparity.flatten(2).gather(2, index.flatten(2)).view_as(pooled)
    return picked / stride, pooled


def hint_gaussian(
    disparity: torch.Tensor, confidence: torch.Tensor, candidates: int, width: float
) -> torch.Tensor:
    """``c * exp(-(d - h)^2 / (2 width^2))`` over the candidates ``d = 0 .. candidates - 1``:
    (B, 1, h, w) hints in candidate units -> (B, candidates, h, w)."""
    steps = torch.arange(candidates, device=disparity.device, dtype=disparity.dtype).view(1, -1, 1, 1)
    return confidence * torch.exp(-((steps - disparity) ** 2) / (2 * width * width))


class HintCostModulation(nn.Module):
    """Adds the hints' Gaussians to the correlation volumes before aggregation.

    Args:
        strides: of the cost volumes (3, 6, 12).
        gain: the initial gain of every scale (learned).
        width: the Gaussian's standard deviation, in candidates of each scale.

    Shapes: volumes [(B, D_s, H / s, W / s)], hints (B, 1, H, W) each -> volumes of the same shapes.
    """

    def __init__(self, strides: tuple[int, ...], gain: float, width: float):
        super().__init__()
        self.strides = tuple(strides)
        self.width = float(width)
        self.gains = nn.Parameter(torch.full((len(self.strides),), float(gain)))

    def forward(
        self, volumes: list[torch.Tensor], hints: tuple[torch.Tensor, torch.Tensor]
    ) -> list[torch.Tensor]:
        modulated = []
        for volume, stride, gain in zip(volumes, self.strides, self.gains):
            disparity, confidence = pool_hints(*hints, stride)
            bias = hint_gaussian(disparity, confidence, volume.shape[1], self.width)
            modulated.append(volume + (gain * bias).to(volume.dtype))
        return modulated


def refinement_hint_inputs(disparity: torch.Tensor, hints: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """The refinement's hint channels at the resolution of ``disparity`` (B, 1, h, w), in pixels
    of that resolution: ``c * (h - d)`` and ``c``, (B, 2, h, w). The hints (B, 1, H, W) are pooled
    to it when coarser (H a multiple of h)."""
    stride = hints[0].shape[-1] // disparity.shape[-1]
    hint, confidence = pool_hints(*hints, stride)
    return torch.cat((confidence * (hint - disparity), confidence), dim=1).to(disparity.dtype)


def _hash_unit(x: torch.Tensor, y: torch.Tensor, salt: float) -> torch.Tensor:
    """A value in [0, 1) that looks random in the integer coordinates ``x, y`` (same shape)."""
    value = torch.sin(x * 12.9898 + y * 78.233 + salt) * 43758.5453
    return value - torch.floor(value)


def hallucinate(
    mes: torch.Tensor, motion: torch.Tensor | None, hints: tuple[torch.Tensor, torch.Tensor], radius: int
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Virtual stack hallucination on the stacked pair (left first, then right).

    Args:
        mes: (2B, L, H, W) MES stacks of the left views then the right views.
        motion: (2B, 1, H, W) their motion maps, or None.
        hints: (B, 1, H, W) disparity (pixels) and confidence of the left views.
        radius: the pattern covers ``2 radius + 1`` pixels square around each correspondence.

    Returns:
        The stacks and motion maps with the pattern written at every hint of confidence > 0 (new
        tensors; the inputs are not changed).
    """
    disparity, confidence = hints
    b = disparity.shape[0]
    levels = mes.shape[1]
    height, width = mes.shape[-2:]
    left, right = mes[:b].clone(), mes[b:].clone()
    left_motion = right_motion = None
    if motion is not None:
        left_motion, right_motion = motion[:b].clone(), motion[b:].clone()
    rows = torch.arange(height, device=mes.device, dtype=disparity.dtype).view(1, 1, -1, 1)
    columns = torch.arange(width, device=mes.device, dtype=disparity.dtype).view(1, 1, 1, -1)
    channel = torch.arange(levels, device=mes.device, dtype=disparity.dtype).view(1, -1, 1, 1)
    trash = height * width
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            # At pixel (y, x): the hint of (y - dy, x - dx), whose pattern covers (y, x) at (dy, dx).
            shifted_d = _shift(disparity, dy, dx)
            shifted_c = _shift(confidence, dy, dx)
            salt = float((dy + radius) * (2 * radius + 1) + dx + radius)
            origin_x, origin_y = columns - dx, rows - dy
            sign = torch.where(_hash_unit(origin_x, origin_y, salt) < 0.5, -1.0, 1.0)
            depth = 1 + torch.floor(_hash_unit(origin_x, origin_y, salt + 0.5) * levels)
            pattern = (sign * (channel < depth)).to(mes.dtype).expand(b, levels, height, width)
            hinted = shifted_c > 0
            left = torch.where(hinted, pattern, left)
            target = torch.round(columns - shifted_d)
            lands = hinted & (target >= 0) & (target <= width - 1)
            index = torch.where(lands, rows * width + target, torch.full_like(target, trash)).long()
            right = _scatter_pixels(right, index, pattern)
            if motion is not None:
                left_motion = torch.where(hinted, torch.ones_like(left_motion), left_motion)
                right_motion = _scatter_pixels(right_motion, index, torch.ones_like(right_motion))
    stacked_motion = None if motion is None else torch.cat((left_motion, right_motion))
    return torch.cat((left, right)), stacked_motion


def _shift(x: torch.Tensor, dy: int, dx: int) -> torch.Tensor:
    """``out[..., y, x] = x[..., y - dy, x - dx]``, zero where that leaves the map."""
    if dy == 0 and dx == 0:
        return x
    padded = F.pad(x, (max(dx, 0), max(-dx, 0), max(dy, 0), max(-dy, 0)))
    height, width = x.shape[-2:]
    top, left = max(-dy, 0), max(-dx, 0)
    return padded[..., top : top + height, left : left + width]


def _scatter_pixels(image: torch.Tensor, index: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``image`` (B, C, H, W) with ``values`` (B, C, H, W) written at the flat pixel ``index``
    (B, 1, H, W) of each source pixel; an index of ``H * W`` writes nowhere."""
    b, c, height, width = image.shape
    flat = torch.cat((image.reshape(b, c, -1), image.new_zeros(b, c, 1)), dim=2)
    flat = flat.scatter(2, index.reshape(b, 1, -1).expand(b, c, -1), values.reshape(b, c, -1))
    return flat[:, :, : height * width].reshape(b, c, height, width)
