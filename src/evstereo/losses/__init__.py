"""Training losses of EV-MGDispNet (paper Eq. 19-23), outside the model.

:func:`compute_loss` takes the model's training outputs, the batch, a :class:`LossConfig` and the
model's disparity range:

>>> from evstereo.models import create_model, random_batch
>>> model = create_model("small").train()
>>> batch = random_batch(1, 24, 48)
>>> total, parts = compute_loss(model(batch), batch, LossConfig(), model.config.max_disparity)
>>> total.backward()
>>> sorted(parts)
['census', 'disparity', 'disparity_1_12', 'disparity_1_2', 'disparity_1_3', 'disparity_1_6', 'disparity_full', 'total']
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from evstereo.config import ConfigError
from evstereo.errors import InvalidArgumentError
from evstereo.losses.census import census_loss, census_transform, smooth_sign
from evstereo.losses.distribution import distribution_loss, target_distribution
from evstereo.losses.pyramid import pyramid_loss, upsample_disparity

PART_NAMES = ("disparity_1_12", "disparity_1_6", "disparity_1_3", "disparity_1_2", "disparity_full")
DISTRIBUTION_PART_NAMES = ("distribution_1_12", "distribution_1_6", "distribution_1_3")


@dataclass(frozen=True)
class LossConfig:
    """Weights and constants of the total loss (Eq. 23).

    ``census_weight`` is the paper's ``lambda`` (0 gives the "w/o census loss" ablation). The census
    window is ``(2 * census_radius + 1)`` pixels square (radius 1: the 8-neighbour code the paper
    describes). ``census_sign_constant`` is ``c`` of the smooth sign ``d / sqrt(d^2 + c)``;
    ``charbonnier_eps`` the ``epsilon`` of Eq. 19. ``pyramid_weights`` weigh the five predictions
    coarse to fine (1/12, 1/6, 1/3, 1/2, full). Pixels are supervised where the ground truth is valid
    and ``0 < d < max_disparity``, the model's range (``ModelConfig.max_disparity``), which
    :func:`compute_loss` takes from its caller: it is not a loss setting.

    ``distribution_weight`` (0 in the paper) adds the cross-entropy of the three cost volumes'
    distributions against a Laplacian target of scale ``distribution_width`` candidates
    (:mod:`evstereo.losses.distribution`), each scale weighed by its ``pyramid_weights`` entry.
    """

    census_weight: float = 0.1
    census_radius: int = 1
    census_sign_constant: float = 0.1
    charbonnier_eps: float = 1e-3
    pyramid_weights: tuple[float, float, float, float, float] = (1 / 3, 2 / 3, 1.0, 1.0, 1.0)
    distribution_weight: float = 0.0
    distribution_width: float = 1.0

    def __post_init__(self):
        if self.census_weight < 0:
            raise ConfigError(f"census_weight: must be >= 0, got {self.census_weight!r}")
        if (
            isinstance(self.census_radius, bool)
            or not isinstance(self.census_radius, int)
            or self.census_radius < 1
        ):
            raise ConfigError(f"census_radius: must be a positive integer, got {self.census_radius!r}")
        if self.census_sign_constant <= 0:
            raise ConfigError(f"census_sign_constant: must be > 0, got {self.census_sign_constant!r}")
        if self.charbonnier_eps <= 0:
            raise ConfigError(f"charbonnier_eps: must be > 0, got {self.charbonnier_eps!r}")
        if (
            not isinstance(self.pyramid_weights, tuple)
            or len(self.pyramid_weights) != len(PART_NAMES)
            or any(w < 0 for w in self.pyramid_weights)
        ):
            raise ConfigError(
                f"pyramid_weights: must be a tuple of {len(PART_NAMES)} non-negative numbers, got {self.pyramid_weights!r}"
            )
        if not self.distribution_weight >= 0:
            raise ConfigError(f"distribution_weight: must be >= 0, got {self.distribution_weight!r}")
        if not self.distribution_width > 0:
            raise ConfigError(f"distribution_width: must be > 0, got {self.distribution_width!r}")


def supervision_mask(batch: dict[str, torch.Tensor], max_disparity: float) -> torch.Tensor:
    """(B, 1, H, W) bool: valid ground truth with ``0 < d < max_disparity``."""
    disparity = batch["disparity"]
    return batch["valid"] & (disparity > 0) & (disparity < max_disparity)


def compute_loss(
    outputs: dict, batch: dict[str, torch.Tensor], config: LossConfig, max_disparity: float
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Eq. 23: weighted smooth-L1 over the pyramid plus ``census_weight`` times the census loss.

    Args:
        outputs: the model's training outputs: ``pyramid``, ``pyramid_strides``, ``eaa_left``, ``eaa_right``.
        batch: with ``disparity`` (B, 1, H, W) float pixels and ``valid`` (B, 1, H, W) bool.
        config: weights and constants.
        max_disparity: the model's disparity range; ground truth at or above it is not supervised.

    Returns:
        The total (0-dim, differentiable) and, for logging, detached 0-dim tensors: ``total``, ``disparity``
        (the weighted pyramid term), one ``disparity_1_12 ... disparity_full`` per prediction
        (unweighted), ``census`` (unweighted; computed only when its weight is positive), and with a
        positive ``distribution_weight`` ``distribution`` (weighted over the scales) and one
        ``distribution_1_12 ... distribution_1_3`` per scale.
    """
    if "pyramid" not in outputs:
        raise KeyError("outputs have no 'pyramid': call the model in training mode (model.train())")
    if not max_disparity > 0:
        raise InvalidArgumentError(f"max_disparity must be > 0, got {max_disparity!r}")
    mask = supervision_mask(batch, max_disparity)
    disparity_term, errors = pyramid_loss(
        outputs["pyramid"], outputs["pyramid_strides"], batch["disparity"], mask, config.pyramid_weights
    )
    total = disparity_term
    parts = {name: error.detach() for name, error in zip(PART_NAMES, errors)}
    parts["disparity"] = disparity_term.detach()
    if config.distribution_weight > 0:
        if "costs" not in outputs:
            raise KeyError(
                "outputs have no 'costs': the distribution loss needs the model's training outputs"
            )
        distribution, errors = distribution_loss(
            outputs["costs"],
            outputs["pyramid_strides"][: len(outputs["costs"])],
            batch["disparity"],
            mask,
            config.pyramid_weights[: len(outputs["costs"])],
            config.distribution_width,
        )
        total = total + config.distribution_weight * distribution
        parts.update({name: error.detach() for name, error in zip(DISTRIBUTION_PART_NAMES, errors)})
        parts["distribution"] = distribution.detach()
    total = add_census_term(total, parts, outputs, batch["disparity"], mask, config)
    parts["total"] = total.detach()
    return total, parts


def add_census_term(
    total: torch.Tensor,
    parts: dict,
    outputs: dict,
    disparity: torch.Tensor,
    mask: torch.Tensor,
    config: LossConfig,
) -> torch.Tensor:
    """``total`` plus ``census_weight`` times the left-right census loss of E_EAA (``outputs``'
    ``eaa_left`` and ``eaa_right``, (B, 1, H, W)) with the right view warped by ``disparity``
    (B, 1, H, W) where ``mask``; the unweighted loss goes to ``parts["census"]``. ``total`` as it
    is when the weight is 0."""
    if config.census_weight <= 0:
        return total
    census = census_loss(
        outputs["eaa_left"],
        outputs["eaa_right"],
        disparity,
        mask,
        config.census_radius,
        config.census_sign_constant,
        config.charbonnier_eps,
    )
    parts["census"] = census.detach()
    return total + config.census_weight * census


__all__ = [
    "LossConfig",
    "census_loss",
    "census_transform",
    "compute_loss",
    "distribution_loss",
    "pyramid_loss",
    "smooth_sign",
    "supervision_mask",
    "target_distribution",
    "upsample_disparity",
]
