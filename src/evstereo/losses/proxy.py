"""The adaptation loss: confidence-weighted smooth-L1 over the pyramid against sparse proxy labels,
plus the left-right census loss on E_EAA warped by those labels (Eq. 19-21 with labels for ground truth).

A label of confidence ``c`` weighs ``c`` times a label of confidence 1; the pyramid term is the
weighted mean over the labelled pixels, so it does not depend on how many there are.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from evstereo.losses import PART_NAMES, LossConfig, add_census_term
from evstereo.losses.pyramid import upsample_disparity


def proxy_loss(
    outputs: dict, batch: dict[str, torch.Tensor], config: LossConfig, max_disparity: float
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total adaptation loss and its detached parts (``disparity``, one per prediction, ``census``, ``total``).

    Args:
        outputs: the model's training outputs (``pyramid``, ``pyramid_strides``, ``eaa_left``, ``eaa_right``).
        batch: with ``proxy_disparity`` (B, 1, H, W) pixels (any value where unlabelled) and
            ``proxy_confidence`` (B, 1, H, W) in [0, 1], 0 where unlabelled.
        config: the pyramid weights and the census settings (``census_weight`` 0: no census term).
        max_disparity: labels at or above the model's range are not used.
    """
    if "pyramid" not in outputs:
        raise KeyError("outputs have no 'pyramid': call the model in training mode (model.train())")
    target = batch["proxy_disparity"]
    weight = batch["proxy_confidence"]
    mask = (weight > 0) & (target >= 0) & (target < max_disparity)
    weight = torch.where(mask, weight, 0)
    target = torch.where(mask, target, 0)
    norm = weight.sum().clamp(min=1e-6)
    height, width = target.shape[-2:]
    errors = []
    for prediction, stride in zip(outputs["pyramid"], outputs["pyramid_strides"]):
        full = upsample_disparity(prediction, stride, height, width)
        per_pixel = F.smooth_l1_loss(full, target, reduction="none", beta=1.0)
        errors.append((per_pixel * weight).sum() / norm)
    total = sum(w * e for w, e in zip(config.pyramid_weights, errors))
    parts = {name: error.detach() for name, error in zip(PART_NAMES, errors)}
    parts["disparity"] = total.detach()
    total = add_census_term(total, parts, outputs, target, mask, config)
    parts["total"] = total.detach()
    return total, parts
