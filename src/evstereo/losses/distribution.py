"""Supervision of the cost volumes' distributions (AcfNet-style), beside the disparity regression.

A soft arg-max learns only from its expectation: any distribution with the right mean is as good as
a peaked one, and at a depth edge the network is free to spread its mass over the foreground and the
background. This loss asks for the distribution itself: at each cost scale ``s`` the softmax over the
candidates is compared by cross-entropy with a target built from the full-resolution ground truth.

Target of a cell at scale ``s``: the mean, over the valid full-resolution pixels the cell covers
(``s x s``, the cell grid of :func:`evstereo.losses.pyramid.upsample_disparity`), of a discretised
Laplacian ``exp(-|d - g / s| / b)`` around each pixel's disparity ``g`` in candidates of that scale,
normalised over the candidates. A cell on a depth edge therefore gets a two-mode target (the share
of each side), which a local soft arg-max can read as its stronger mode; a cell inside a surface gets
one sharp mode. ``b`` (``width``) is in candidates of the scale.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F


def target_distribution(
    disparity: torch.Tensor, mask: torch.Tensor, stride: int, num_candidates: int, width: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The target distribution of every cell at 1/``stride`` and the share of it that is supervised.

    Args:
        disparity: (B, 1, H, W) ground truth, full-resolution pixels.
        mask: (B, 1, H, W) bool, the pixels to supervise.
        stride: the scale's integer stride ``s``.
        num_candidates: ``D_s``.
        width: Laplacian scale ``b`` in candidates.

    Returns:
        ``target`` (B, D_s, ceil(H / s), ceil(W / s)), summing to 1 over the candidates where
        ``coverage`` > 0 (zero elsewhere), and ``coverage`` (B, 1, ceil(H / s), ceil(W / s)): the
        supervised share of the cell's pixels.
    """
    candidates = torch.arange(num_candidates, device=disparity.device, dtype=torch.float32).view(1, -1, 1, 1)
    weights = mask.float()
    logits = -(candidates - disparity.float() / stride).abs() / width
    per_pixel = logits.softmax(dim=1) * weights
    pooled = F.avg_pool2d(per_pixel, stride, stride, ceil_mode=True)
    coverage = F.avg_pool2d(weights, stride, stride, ceil_mode=True)
    target = pooled / coverage.clamp(min=1e-12)
    return target, coverage


def distribution_loss(
    costs: Sequence[torch.Tensor],
    strides: Sequence[int],
    disparity: torch.Tensor,
    mask: torch.Tensor,
    weights: Sequence[float],
    width: float,
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """Weighted sum over the cost scales of the mean cross-entropy of ``softmax(cost)`` and the target.

    Args:
        costs: the aggregated volumes (B, D_s, h_s, w_s), ``h_s = ceil(H / s)``.
        strides: their strides ``s``.
        disparity, mask: (B, 1, H, W) ground truth in pixels and the pixels to supervise.
        weights: one weight per scale.
        width: the target's Laplacian scale in candidates.

    Returns:
        The weighted sum (0-dim) and the unweighted mean cross-entropy of each scale (in nats),
        averaged over cells weighted by their supervised share; zero when nothing is supervised.
    """
    if not len(costs) == len(strides) == len(weights):
        raise ValueError(f"{len(costs)} cost volumes, {len(strides)} strides and {len(weights)} weights")
    disparity = torch.where(mask, disparity, 0)
    errors = []
    for cost, stride in zip(costs, strides):
        with torch.no_grad():
            target, coverage = target_distribution(disparity, mask, stride, cost.shape[1], width)
        target, coverage = (
            target[..., : cost.shape[-2], : cost.shape[-1]],
            coverage[..., : cost.shape[-2], : cost.shape[-1]],
        )
        cross_entropy = -(target * cost.float().log_softmax(dim=1)).sum(dim=1, keepdim=True)
        errors.append((cross_entropy * coverage).sum() / coverage.sum().clamp(min=1e-12))
    total = sum(w * e for w, e in zip(weights, errors))
    return total, errors
