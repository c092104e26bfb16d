"""Losses: pyramid smooth-L1 (Eq. 22-23) and the left-right census loss (Eq. 19-21)."""

from __future__ import annotations

import pytest
import torch

from evstereo.config import ConfigError, from_dict, to_dict
from evstereo.losses import (
    LossConfig,
    census_loss,
    census_transform,
    compute_loss,
    distribution_loss,
    pyramid_loss,
    smooth_sign,
    target_distribution,
    upsample_disparity,
)
from evstereo.models.ops import compiled


def test_upsampling_a_constant_disparity_scales_it_and_crops():
    coarse = torch.full((2, 1, 4, 6), 5.0)
    full = upsample_disparity(coarse, 3, 10, 17)
    assert full.shape == (2, 1, 10, 17)
    torch.testing.assert_close(full, torch.full_like(full, 15.0))
    torch.testing.assert_close(upsample_disparity(coarse, 1, 3, 5), coarse[..., :3, :5])


def test_upsampling_keeps_pixel_centres_aligned():
    # A disparity that grows linearly with x at 1/2 must stay linear (and scaled) at full size.
    x_half = torch.arange(8.0).view(1, 1, 1, 8).expand(1, 1, 4, 8)
    full = upsample_disparity(x_half, 2, 8, 16)
    x_full = (torch.arange(16.0) + 0.5) / 2 - 0.5
    torch.testing.assert_close(full[0, 0, 0, 1:-1], 2 * x_full[1:-1])


def test_pyramid_loss_is_smooth_l1_on_the_mask_with_weights():
    target = torch.full((1, 1, 6, 6), 10.0)
    mask = torch.zeros(1, 1, 6, 6, dtype=torch.bool)
    mask[..., :3, :] = True
    exact = torch.full((1, 1, 6, 6), 10.0)
    small_error = exact + 0.5  # 0.5 * 0.5^2 = 0.125
    large_error = exact - 3.0  # 3 - 0.5 = 2.5
    large_error[..., 3:, :] = 1000.0  # outside the mask: ignored
    total, errors = pyramid_loss([exact, small_error, large_error], [1, 1, 1], target, mask, [1.0, 2.0, 0.5])
    torch.testing.assert_close(torch.stack(errors), torch.tensor([0.0, 0.125, 2.5]))
    torch.testing.assert_close(total, torch.tensor(2 * 0.125 + 0.5 * 2.5))


def test_pyramid_loss_with_empty_mask_and_nan_outside_it_is_zero_with_finite_gradient():
    target = torch.full((1, 1, 6, 6), float("nan"))
    prediction = torch.full((1, 1, 2, 2), 3.0, requires_grad=True)
    mask = torch.zeros(1, 1, 6, 6, dtype=torch.bool)
    total, _ = pyramid_loss([prediction], [3], target, mask, [1.0])
    total.backward()
    assert total.item() == 0.0
    assert torch.isfinite(prediction.grad).all()


def test_smooth_sign_tends_to_the_sign_and_has_a_gradient():
    x = torch.tensor([-2.0, -0.5, 0.0, 0.5, 2.0], requires_grad=True)
    torch.testing.assert_close(smooth_sign(x, 1e-8), torch.sign(x.detach()), atol=1e-6, rtol=0)
    smooth_sign(x, 0.1).sum().backward()
    assert (x.grad > 0).all()


def test_census_transform_of_a_peak_by_hand():
    image = torch.zeros(1, 1, 5, 5)
    image[..., 2, 2] = 1.0
    code = census_transform(image, 1, 1e-12)
    # At the peak every neighbour is darker: -(4 * 2 + 4 * 4) = -24.
    assert code[0, 0, 2, 2].item() == pytest.approx(-24.0)
    # Left of it, only the peak (at (+1, 0), weight 2) is brighter.
    assert code[0, 0, 2, 1].item() == pytest.approx(2.0)
    # Diagonal neighbour: the peak at (+1, +1) has weight 4.
    assert code[0, 0, 1, 1].item() == pytest.approx(4.0)
    assert code[0, 0, 0, 0].item() == pytest.approx(0.0)


def shifted_pair(disparity: int, seed: int = 0, size=(12, 20)):
    gen = torch.Generator().manual_seed(seed)
    right = torch.rand(1, 1, *size, generator=gen)
    left = torch.zeros_like(right)
    left[..., disparity:] = right[..., :-disparity]  # left(x) = right(x - d)
    gt = torch.full_like(right, float(disparity))
    valid = torch.ones_like(right, dtype=torch.bool)
    return left, right, gt, valid


@pytest.mark.parametrize("radius", [1, 2])
def test_census_kernels_match_the_shifted_formulation_values_and_gradients(radius):
    gen = torch.Generator().manual_seed(0)
    image = torch.randn(2, 1, 5, 7, generator=gen, dtype=torch.float64).requires_grad_()
    upstream = torch.randn(2, 1, 5, 7, generator=gen, dtype=torch.float64)
    fast = census_transform(image, radius, 0.1)
    with compiled.disabled():
        slow = census_transform(image, radius, 0.1)
    torch.testing.assert_close(fast, slow, rtol=0, atol=1e-12)
    (fast_grad,), (slow_grad,) = (torch.autograd.grad(y, [image], upstream) for y in (fast, slow))
    torch.testing.assert_close(fast_grad, slow_grad, rtol=0, atol=1e-12)


def test_census_loss_is_minimal_when_the_right_frame_is_the_exact_warp_of_the_left():
    left, right, gt, valid = shifted_pair(3)
    eps = 1e-3
    exact = census_loss(left, right, gt, valid, 1, 0.1, eps)
    assert exact.item() == pytest.approx(eps, rel=1e-4)
    wrong_disparity = census_loss(left, right, gt + 1, valid, 1, 0.1, eps)
    noisy = census_loss(left + 0.3 * torch.rand_like(left), right, gt, valid, 1, 0.1, eps)
    assert wrong_disparity > 10 * exact
    assert noisy > 10 * exact


def test_census_loss_uses_only_pixels_with_valid_ground_truth_and_source():
    left, right, gt, valid = shifted_pair(3)
    corrupted = left.clone()
    corrupted[..., :, 10:] = 5.0  # garbage where the ground truth will be marked invalid
    valid[..., :, 9:] = False
    loss = census_loss(corrupted, right, gt, valid, 1, 0.1, 1e-3)
    assert loss.item() == pytest.approx(1e-3, rel=1e-4)
    nothing = census_loss(left, right, gt, torch.zeros_like(valid), 1, 0.1, 1e-3)
    assert nothing.item() == 0.0


def test_census_loss_has_gradients_for_both_frames():
    left, right, gt, valid = shifted_pair(2, size=(10, 14))
    left = (left + 0.2 * torch.rand_like(left)).requires_grad_()
    right = right.clone().requires_grad_()
    census_loss(left, right, gt, valid, 2, 0.1, 1e-3).backward()
    assert left.grad.abs().sum() > 0
    assert right.grad.abs().sum() > 0


def fake_outputs_and_batch(seed=0):
    gen = torch.Generator().manual_seed(seed)
    b, h, w = 2, 12, 18
    pyramid = [torch.rand(b, 1, -(-h // s), -(-w // s), generator=gen) * 10 / s for s in (12, 6, 3, 2, 1)]
    outputs = {
        "pyramid": pyramid,
        "pyramid_strides": (12, 6, 3, 2, 1),
        "eaa_left": torch.rand(b, 1, h, w, generator=gen),
        "eaa_right": torch.rand(b, 1, h, w, generator=gen),
        "disparity": pyramid[-1],
    }
    batch = {
        "disparity": torch.rand(b, 1, h, w, generator=gen) * 10,
        "valid": torch.rand(b, 1, h, w, generator=gen) > 0.2,
    }
    return outputs, batch


def test_compute_loss_adds_the_weighted_census_term_and_reports_the_parts():
    outputs, batch = fake_outputs_and_batch()
    config = LossConfig(census_weight=0.5)
    total, parts = compute_loss(outputs, batch, config, 48)
    expected_keys = {"total", "disparity", "census"}
    expected_keys |= {"disparity_1_12", "disparity_1_6", "disparity_1_3", "disparity_1_2", "disparity_full"}
    assert set(parts) == expected_keys
    torch.testing.assert_close(total, parts["disparity"] + 0.5 * parts["census"])
    pyramid = [
        parts[k]
        for k in ("disparity_1_12", "disparity_1_6", "disparity_1_3", "disparity_1_2", "disparity_full")
    ]
    weighted = sum(w * p for w, p in zip(config.pyramid_weights, pyramid))
    torch.testing.assert_close(parts["disparity"], weighted)
    assert all(not p.requires_grad for p in parts.values())


def test_compute_loss_without_census_and_with_the_disparity_mask():
    outputs, batch = fake_outputs_and_batch()
    total, parts = compute_loss(outputs, batch, LossConfig(census_weight=0.0), 48)
    assert "census" not in parts
    torch.testing.assert_close(total, parts["disparity"])
    # Ground truth at or above max_disparity is not supervised.
    batch["disparity"] = batch["disparity"] + 100
    _, parts = compute_loss(outputs, batch, LossConfig(census_weight=0.0), 50)
    assert parts["disparity"].item() == 0.0
    with pytest.raises(ValueError, match="max_disparity must be > 0"):
        compute_loss(outputs, batch, LossConfig(), 0.0)


def test_compute_loss_needs_training_outputs():
    outputs, batch = fake_outputs_and_batch()
    del outputs["pyramid"]
    with pytest.raises(KeyError, match="training mode"):
        compute_loss(outputs, batch, LossConfig(), 48)


@pytest.mark.parametrize(
    "field, value",
    [
        ("census_weight", -1.0),
        ("census_radius", 0),
        ("census_sign_constant", 0.0),
        ("charbonnier_eps", 0.0),
        ("pyramid_weights", (1.0, 1.0)),
    ],
)
def test_loss_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        LossConfig(**{field: value})


def test_loss_config_round_trips_through_a_dict():
    config = LossConfig(census_weight=0.2, pyramid_weights=(0.1, 0.2, 0.3, 0.4, 0.5))
    assert from_dict(LossConfig, to_dict(config)) == config


def test_distribution_target_of_a_cell_on_an_edge_holds_both_sides():
    disparity = torch.zeros(1, 1, 3, 6)
    disparity[..., :4] = 6.0  # columns 0-3 at 2 candidates (stride 3), 4-5 at 5 candidates
    disparity[..., 4:] = 15.0
    mask = torch.ones_like(disparity, dtype=torch.bool)
    mask[0, 0, 0, 0] = False
    target, coverage = target_distribution(disparity, mask, stride=3, num_candidates=8, width=0.1)
    assert target.shape == (1, 8, 1, 2)
    torch.testing.assert_close(target.sum(1), torch.ones(1, 1, 2))
    torch.testing.assert_close(coverage, torch.tensor([[[[8 / 9, 1.0]]]]))
    torch.testing.assert_close(target[0, 2, 0, 0], torch.tensor(1.0), atol=1e-3, rtol=0)
    torch.testing.assert_close(target[0, [2, 5], 0, 1], torch.tensor([1 / 3, 2 / 3]), atol=1e-3, rtol=0)


def test_distribution_loss_is_smallest_at_the_target():
    disparity = torch.full((1, 1, 6, 6), 7.5)
    mask = torch.ones_like(disparity, dtype=torch.bool)
    target, _ = target_distribution(disparity, mask, 3, 6, width=1.0)
    at_target = target.log().requires_grad_()
    loss, (error,) = distribution_loss([at_target], [3], disparity, mask, [1.0], width=1.0)
    loss.backward()
    assert at_target.grad.abs().max() < 1e-6
    entropy = -(target * target.log()).sum(1).mean()
    torch.testing.assert_close(error, entropy)
    worse, _ = distribution_loss([torch.zeros(1, 6, 2, 2)], [3], disparity, mask, [1.0], width=1.0)
    assert worse > loss


def test_distribution_loss_ignores_unsupervised_pixels_and_is_reported():
    batch_disparity = torch.full((1, 1, 6, 6), 4.0)
    mask = torch.zeros_like(batch_disparity, dtype=torch.bool)
    loss, _ = distribution_loss([torch.randn(1, 4, 2, 2)], [3], batch_disparity, mask, [1.0], width=1.0)
    assert loss == 0
    outputs = {
        "pyramid": [torch.full((1, 1, 2, 2), 1.0)] * 3
        + [torch.full((1, 1, 3, 3), 2.0)] * 1
        + [batch_disparity],
        "pyramid_strides": (12, 6, 3, 2, 1),
        "costs": [torch.randn(1, 4, 1, 1), torch.randn(1, 8, 1, 1), torch.randn(1, 16, 2, 2)],
        "eaa_left": torch.rand(1, 1, 6, 6),
        "eaa_right": torch.rand(1, 1, 6, 6),
    }
    batch = {"disparity": batch_disparity, "valid": torch.ones_like(mask)}
    _, parts = compute_loss(outputs, batch, LossConfig(distribution_weight=0.5), 48)
    assert {"distribution", "distribution_1_12", "distribution_1_6", "distribution_1_3"} <= set(parts)
    _, plain = compute_loss(outputs, batch, LossConfig(), 48)
    assert "distribution" not in plain
    torch.testing.assert_close(parts["total"] - plain["total"], 0.5 * parts["distribution"])


@pytest.mark.parametrize("field, value", [("distribution_weight", -0.1), ("distribution_width", 0.0)])
def test_distribution_settings_out_of_range_are_refused(field, value):
    with pytest.raises(ConfigError, match=field):
        LossConfig(**{field: value})
