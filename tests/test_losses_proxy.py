"""The adaptation loss (:func:`evstereo.losses.proxy.proxy_loss`) weighs each label by its
confidence: checked against a reference written out pixel by pixel in numpy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from evstereo.losses import PART_NAMES, LossConfig
from evstereo.losses.proxy import proxy_loss

MAX_DISPARITY = 48.0
WEIGHTS = (0.5, 1.0, 2.0, 3.0, 4.0)


def _smooth_l1(difference: np.ndarray) -> np.ndarray:
    size = np.abs(difference)
    return np.where(size < 1, 0.5 * size**2, size - 0.5)


def _case(seed: int = 0) -> tuple[dict, dict, list[np.ndarray], np.ndarray, np.ndarray]:
    """Five full-resolution predictions (stride 1, so no resampling), labels with confidences
    spread over (0, 1], some unlabelled pixels and some labels out of the model's range."""
    rng = np.random.default_rng(seed)
    shape = (2, 1, 6, 7)
    predictions = [rng.uniform(0, 40, shape) for _ in PART_NAMES]
    target = rng.uniform(0, 40, shape)
    confidence = rng.uniform(0.05, 1.0, shape)
    confidence[rng.random(shape) < 0.3] = 0  # unlabelled
    target[0, 0, 0, :3] = [MAX_DISPARITY, MAX_DISPARITY + 5, -1.0]  # out of range: not used
    outputs = {
        "pyramid": [torch.tensor(p, dtype=torch.float64) for p in predictions],
        "pyramid_strides": [1] * len(PART_NAMES),
    }
    batch = {
        "proxy_disparity": torch.tensor(target, dtype=torch.float64),
        "proxy_confidence": torch.tensor(confidence, dtype=torch.float64),
    }
    return outputs, batch, predictions, target, confidence


def _reference(predictions: list[np.ndarray], target: np.ndarray, confidence: np.ndarray) -> float:
    """sum_s w_s * sum_p c_p * smoothL1(pred_s,p - t_p) / sum_p c_p over the usable labels."""
    usable = (confidence > 0) & (target >= 0) & (target < MAX_DISPARITY)
    c = np.where(usable, confidence, 0.0)
    total = 0.0
    for weight, prediction in zip(WEIGHTS, predictions):
        per_pixel = _smooth_l1(prediction - np.where(usable, target, 0))
        total += weight * float((c * per_pixel).sum() / c.sum())
    return total


def _loss(outputs: dict, batch: dict) -> float:
    config = LossConfig(census_weight=0.0, pyramid_weights=WEIGHTS)
    total, _ = proxy_loss(outputs, batch, config, MAX_DISPARITY)
    return float(total)


def test_the_loss_is_the_confidence_weighted_mean_of_the_smooth_l1_errors():
    outputs, batch, predictions, target, confidence = _case()
    assert _loss(outputs, batch) == pytest.approx(_reference(predictions, target, confidence), rel=1e-12)


def test_the_confidences_change_the_loss_as_their_weights_and_not_by_their_count():
    outputs, batch, predictions, target, confidence = _case(seed=1)
    # Positive control: the reference with every label weighed 1 differs from the weighted one, so
    # a loss that ignored the confidences would fail the comparison above.
    flat = np.where(confidence > 0, 1.0, 0.0)
    assert abs(_reference(predictions, target, flat) - _reference(predictions, target, confidence)) > 1e-3
    # One label made ten times as confident moves the loss as the reference says.
    louder = confidence.copy()
    labelled = np.argwhere((confidence > 0) & (target >= 0) & (target < MAX_DISPARITY))
    louder[tuple(labelled[5])] *= 10
    batch["proxy_confidence"] = torch.tensor(louder)
    assert _loss(outputs, batch) == pytest.approx(_reference(predictions, target, louder), rel=1e-12)
    # Scaling every confidence by a constant changes nothing (a weighted mean, not a sum).
    batch["proxy_confidence"] = torch.tensor(confidence * 0.25)
    assert _loss(outputs, batch) == pytest.approx(_reference(predictions, target, confidence), rel=1e-12)


def test_unlabelled_and_out_of_range_pixels_do_not_reach_the_loss_or_its_gradient():
    outputs, batch, predictions, target, confidence = _case(seed=2)
    before = _loss(outputs, batch)
    unused = (confidence == 0) | (target >= MAX_DISPARITY) | (target < 0)
    noisy = np.where(unused, 1e6, target)  # whatever unused pixels hold
    batch["proxy_disparity"] = torch.tensor(noisy)
    outputs["pyramid"][-1].requires_grad_(True)
    total, _ = proxy_loss(
        outputs, batch, LossConfig(census_weight=0.0, pyramid_weights=WEIGHTS), MAX_DISPARITY
    )
    assert float(total.detach()) == pytest.approx(before, rel=1e-12)
    total.backward()
    gradient = outputs["pyramid"][-1].grad.numpy()
    assert np.all(gradient[unused] == 0) and np.any(gradient[~unused] != 0)
