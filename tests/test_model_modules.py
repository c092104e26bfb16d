"""The network's modules one by one: shapes, and the properties each equation promises."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from evstereo.models.aggregation import AdaptiveAggregation
from evstereo.models.cost import correlation_volume, sliced_correlation_volume
from evstereo.models.disparity import local_soft_argmax, soft_argmax, winner_take_all
from evstereo.models.eaa import EdgeAwareAggregation
from evstereo.models.features import FeatureExtractor
from evstereo.models.mga import (
    MotionGuidedAttention,
    reference_points,
    sine_position_embedding,
    softmax_last_dim,
)
from evstereo.models.refinement import ConvexUpsampling, StereoDRNetRefinement
from evstereo.models.warp import warp_right_to_left


def sparse_mes(b, channels, h, w, seed=0):
    gen = torch.Generator().manual_seed(seed)
    sign = torch.randint(0, 2, (b, channels, h, w), generator=gen).float() * 2 - 1
    return sign * (torch.rand(b, channels, h, w, generator=gen) < 0.3)


def test_eaa_output_is_a_convex_combination_of_the_mes_channels():
    eaa = EdgeAwareAggregation(5, 4, spade_hidden=4).eval()
    mes = sparse_mes(2, 5, 16, 24)
    motion = torch.rand(2, 1, 16, 24)
    weights = eaa.channel_weights(mes, motion)
    assert weights.shape == (2, 5, 16, 24)
    torch.testing.assert_close(weights.sum(1), torch.ones(2, 16, 24))
    frame = eaa(mes, motion)
    assert frame.shape == (2, 1, 16, 24)
    torch.testing.assert_close(frame, (weights * mes).sum(1, keepdim=True))
    assert frame.abs().max() <= 1 + 1e-6


def test_eaa_is_modulated_by_motion_only_with_spade():
    mes = sparse_mes(1, 5, 16, 16)
    motion_a, motion_b = torch.rand(1, 1, 16, 16), torch.rand(1, 1, 16, 16)
    with_spade = EdgeAwareAggregation(5, 4, spade_hidden=4).eval()
    assert not torch.allclose(with_spade(mes, motion_a), with_spade(mes, motion_b))
    plain = EdgeAwareAggregation(5, 4, spade_hidden=None).eval()
    torch.testing.assert_close(plain(mes, motion_a), plain(mes, motion_b))
    assert not any("gamma" in name for name, _ in plain.named_parameters())


def test_eaa_rejects_sizes_it_cannot_pool():
    with pytest.raises(ValueError, match="multiple of 8"):
        EdgeAwareAggregation(5, 4, spade_hidden=4)(sparse_mes(1, 5, 12, 16), torch.rand(1, 1, 12, 16))


def test_feature_pyramid_shapes():
    extractor = FeatureExtractor(1, 4, (1, 2, 1), 16, deformable_groups=2)
    levels = extractor(torch.randn(2, 1, 48, 72))
    assert [tuple(x.shape) for x in levels] == [(2, 16, 16, 24), (2, 16, 8, 12), (2, 16, 4, 6)]
    with pytest.raises(ValueError, match="multiple of 12"):
        extractor(torch.randn(1, 1, 40, 72))


def test_sine_position_embedding_and_reference_points():
    emb = sine_position_embedding(3, 5, 8)
    assert emb.shape == (15, 8)
    # y half: first 4 channels depend on the row only; channel 0 is sin(2 pi (row + 0.5) / 3).
    grid = emb.view(3, 5, 8)
    torch.testing.assert_close(grid[:, 0, :4], grid[:, 4, :4])
    torch.testing.assert_close(grid[:, 0, 0], torch.sin(2 * math.pi * (torch.arange(3.0) + 0.5) / 3))
    torch.testing.assert_close(grid[0, :, 4:], grid[2, :, 4:])
    refs = reference_points(2, 4)
    torch.testing.assert_close(refs[0], torch.tensor([0.125, 0.25]))
    torch.testing.assert_close(refs[5], torch.tensor([0.375, 0.75]))


def run_last_layer_on_every_query(mga, features, motion):
    """The MGA encoder without the last-layer shortcut: every level's queries go through every layer."""
    masked = [f * torch.nn.functional.adaptive_avg_pool2d(motion, f.shape[-2:]) for f in features]
    levels = features + masked
    shapes = [tuple(x.shape[-2:]) for x in levels]
    c = features[0].shape[1]
    tokens = torch.cat([x.flatten(2).transpose(1, 2) for x in levels], dim=1)
    positions = torch.cat(
        [sine_position_embedding(h, w, c) + mga.level_embedding[i] for i, (h, w) in enumerate(shapes)]
    ).unsqueeze(0)
    references = torch.cat([reference_points(h, w) for h, w in shapes])
    for layer in mga.layers:
        tokens = layer(tokens, positions, references, tokens, shapes)
    kept = tokens[:, sum(h * w for h, w in shapes[:3]) :]
    sizes = [h * w for h, w in shapes[3:]]
    return [
        p.transpose(1, 2).reshape(features[0].shape[0], c, h, w)
        for p, (h, w) in zip(kept.split(sizes, 1), shapes[3:])
    ]


def test_mga_keeps_the_motion_levels_and_its_last_layer_shortcut_changes_nothing():
    torch.manual_seed(0)
    mga = MotionGuidedAttention(16, layers=2, heads=4, points=2, ffn_channels=32, dropout=0.0).eval()
    with torch.no_grad():  # random offsets and weights, so that the attention really moves things
        for layer in mga.layers:
            layer.attention.sampling_offsets.weight.normal_(0, 0.5)
            layer.attention.attention_weights.weight.normal_(0, 0.5)
    features = [torch.randn(2, 16, 8, 12), torch.randn(2, 16, 4, 6), torch.randn(2, 16, 2, 3)]
    motion = torch.rand(2, 1, 24, 36)
    outputs = mga(features, motion)
    assert [tuple(x.shape) for x in outputs] == [tuple(f.shape) for f in features]
    for fast, full in zip(outputs, run_last_layer_on_every_query(mga, features, motion)):
        torch.testing.assert_close(fast, full, rtol=1e-5, atol=1e-5)
    zero_motion = mga(features, torch.zeros_like(motion))
    assert not torch.allclose(zero_motion[0], outputs[0])


def test_correlation_volume_is_eq16():
    gen = torch.Generator().manual_seed(0)
    left, right = torch.randn(2, 3, 4, 7, generator=gen), torch.randn(2, 3, 4, 7, generator=gen)
    volume = correlation_volume(left, right, 5)
    assert volume.shape == (2, 5, 4, 7)
    for d in range(5):
        for x in range(7):
            expected = (left[..., x] * right[..., x - d]).mean(1) if x >= d else torch.zeros(2, 4)
            torch.testing.assert_close(volume[:, d, :, x], expected)


@pytest.mark.parametrize("channels_last", [False, True])
def test_correlation_kernels_match_the_sliced_formulation_values_and_gradients(channels_last):
    gen = torch.Generator().manual_seed(1)
    left, right = (torch.randn(2, 5, 3, 6, generator=gen, dtype=torch.float64) for _ in range(2))
    if channels_last:
        left, right = (x.contiguous(memory_format=torch.channels_last) for x in (left, right))
    inputs = [x.requires_grad_() for x in (left, right)]
    upstream = torch.randn(2, 8, 3, 6, generator=gen, dtype=torch.float64)  # 8 candidates > width 6
    fast = correlation_volume(*inputs, 8)
    slow = sliced_correlation_volume(*inputs, 8)
    torch.testing.assert_close(fast, slow, rtol=0, atol=1e-12)
    for a, b in zip(torch.autograd.grad(fast, inputs, upstream), torch.autograd.grad(slow, inputs, upstream)):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-12)


def test_softmax_last_dim_is_softmax_values_and_gradients():
    gen = torch.Generator().manual_seed(2)
    x = (
        torch.randn(3, 4, 12, generator=gen, dtype=torch.float64) * 30
    ).requires_grad_()  # exp would overflow
    upstream = torch.randn(3, 4, 12, generator=gen, dtype=torch.float64)
    fast, slow = softmax_last_dim(x), x.softmax(-1)
    torch.testing.assert_close(fast, slow, rtol=0, atol=1e-14)
    (fast_grad,), (slow_grad,) = (torch.autograd.grad(y, [x], upstream) for y in (fast, slow))
    torch.testing.assert_close(fast_grad, slow_grad, rtol=0, atol=1e-14)


def test_adaptive_aggregation_keeps_the_three_shapes():
    aggregation = AdaptiveAggregation(8, fusions=2, deformable_fusions=1, deformable_groups=2)
    volumes = [torch.randn(2, 8, 8, 12), torch.randn(2, 4, 4, 6), torch.randn(2, 2, 2, 3)]
    assert [tuple(v.shape) for v in aggregation(volumes)] == [tuple(v.shape) for v in volumes]


def test_soft_argmax_and_winner_take_all():
    volume = torch.full((1, 6, 1, 2), -1e4)
    volume[0, 4, 0, 0] = 0.0
    volume[0, 1, 0, 1] = volume[0, 3, 0, 1] = 0.0
    torch.testing.assert_close(soft_argmax(volume), torch.tensor([[[[4.0, 2.0]]]]))
    torch.testing.assert_close(winner_take_all(volume)[0, 0, 0, 0], torch.tensor(4.0))


def test_warp_by_an_integer_disparity_is_a_shift():
    right = torch.arange(12.0).view(1, 1, 1, 12).repeat(1, 2, 3, 1)
    warped, in_bounds = warp_right_to_left(right, torch.full((1, 1, 3, 12), 2.0))
    torch.testing.assert_close(warped[..., 2:], right[..., :-2])
    torch.testing.assert_close(warped[..., :2], torch.zeros(1, 2, 3, 2))  # border padding: column 0
    assert in_bounds[..., 2:].all() and not in_bounds[..., :2].any()
    zeros, _ = warp_right_to_left(right + 1, torch.full((1, 1, 3, 12), 2.5), padding="zeros")
    torch.testing.assert_close(zeros[..., 3:], (right + 1)[..., :-3] + 0.5)
    assert zeros[..., 0].abs().max() == 0


def test_refinement_upsamples_and_scales_a_coarse_disparity():
    refinement = StereoDRNetRefinement(1, 8)
    with torch.no_grad():
        refinement.to_residual.weight.zero_()
        refinement.to_residual.bias.zero_()
    coarse = torch.full((2, 1, 6, 8), 4.0)
    left, right = torch.randn(2, 1, 12, 16), torch.randn(2, 1, 12, 16)
    refined = refinement(coarse, left, right)
    assert refined.shape == (2, 1, 12, 16)
    torch.testing.assert_close(refined, torch.full_like(refined, 8.0))


def two_plane_volume(width=12, edge=6, near=9, far=2, mix=0.4):
    """Costs of a row crossing a depth edge: log-probabilities of far / near, mixed near the edge.

    Columns left of ``edge`` see the far plane, the others the near one; the two columns on either
    side of the edge (a coarse cell straddling it) hold both modes, the own one weighing ``1 - mix``.
    """
    probabilities = torch.full((1, 12, 1, width), 1e-6)
    for x in range(width):
        own, other = (far, near) if x < edge else (near, far)
        share = mix if abs(x - edge + 0.5) < 2 else 0.0
        probabilities[0, own, 0, x] += 1 - share
        probabilities[0, other, 0, x] += share
    return probabilities.log()


def test_local_soft_argmax_keeps_a_depth_edge_that_soft_argmax_blurs():
    volume = two_plane_volume()
    truth = torch.tensor([2.0] * 6 + [9.0] * 6)
    soft = soft_argmax(volume)[0, 0, 0]
    local = local_soft_argmax(volume, radius=2)[0, 0, 0]
    assert (local - truth).abs().max() < 1e-3
    assert (soft - truth).abs().max() > 2.5  # 40 % of the other mode, 7 px away
    assert (local - truth).abs().sum() < (soft - truth).abs().sum() / 100


def test_local_soft_argmax_is_the_soft_argmax_of_its_window():
    volume = torch.randn(2, 10, 3, 4)
    assert torch.allclose(local_soft_argmax(volume, radius=9), soft_argmax(volume))
    best = volume.argmax(1, keepdim=True)
    window = volume.masked_fill((torch.arange(10).view(1, -1, 1, 1) - best).abs() > 1, float("-inf"))
    torch.testing.assert_close(local_soft_argmax(volume, radius=1), soft_argmax(window))
    grad_volume = volume.clone().requires_grad_()
    local_soft_argmax(grad_volume, radius=1).sum().backward()
    outside = (torch.arange(10).view(1, -1, 1, 1) - best).abs() > 1
    assert grad_volume.grad[outside].abs().max() == 0 and grad_volume.grad[~outside].abs().sum() > 0


def test_convex_upsampling_of_a_constant_is_the_scaled_constant():
    upsampling = ConvexUpsampling(4, factor=2)
    fine = upsampling(torch.full((2, 1, 3, 5), 3.0), torch.randn(2, 4, 3, 5))
    assert fine.shape == (2, 1, 6, 10)
    torch.testing.assert_close(fine, torch.full_like(fine, 6.0))


def test_convex_upsampling_can_keep_a_step_that_bilinear_turns_into_a_ramp():
    upsampling = ConvexUpsampling(1, factor=2)
    coarse = torch.tensor([[[[1.0, 1.0, 5.0, 5.0]]]])
    # Weights that pick the centre coarse pixel: nearest-neighbour upsampling, a step stays a step.
    with torch.no_grad():
        last = upsampling.mask[1]
        last.weight.zero_()
        last.bias.zero_()
        last.bias.view(9, 4)[4] = 50.0
    fine = upsampling(coarse, torch.zeros(1, 1, 1, 4))[0, 0, 0]
    torch.testing.assert_close(fine, torch.tensor([2.0, 2, 2, 2, 10, 10, 10, 10]))
    bilinear = F.interpolate(coarse, scale_factor=2, mode="bilinear", align_corners=False)[0, 0, 0] * 2
    assert 2 < bilinear[3] < 10 and 2 < bilinear[4] < 10
