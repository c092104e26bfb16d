"""The inference-only compiled kernels (EAA's softmax-weighted sum, deformable attention from the
network's raw outputs) give what the PyTorch formulation gives, and only where no gradient is needed."""

from __future__ import annotations

import pytest
import torch

from evstereo.models import EVMGDispNet, ModelConfig
from evstereo.models.eaa import softmax_weighted_sum
from evstereo.models.example_input import random_batch
from evstereo.models.mga import softmax_last_dim
from evstereo.models.ops import compiled, ms_deform_attn
from evstereo.models.ops.ms_deform_attn import fused_inference_applies, ms_deform_attn_from_logits


def reference_weighted_sum(logits, values):
    return (torch.softmax(logits.double(), dim=1) * values.double()).sum(dim=1, keepdim=True)


@pytest.mark.parametrize("channels_last", [True, False])
def test_the_softmax_weighted_sum_kernel_equals_softmax_then_sum(channels_last):
    generator = torch.Generator().manual_seed(0)
    logits = 4 * torch.randn(2, 10, 24, 40, generator=generator)
    values = torch.randint(-1, 2, (2, 10, 24, 40), generator=generator).float()
    if channels_last:
        logits = logits.contiguous(memory_format=torch.channels_last)
        values = values.contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        got = softmax_weighted_sum(logits, values)
    assert got.shape == (2, 1, 24, 40)
    torch.testing.assert_close(got.double(), reference_weighted_sum(logits, values), rtol=0, atol=1e-6)
    assert float(got.abs().max()) > 0.5  # a control: the sums are not all about 0


def test_the_softmax_weighted_sum_keeps_its_gradient_where_one_is_needed():
    logits = torch.randn(1, 4, 8, 8, requires_grad=True)
    values = torch.randn(1, 4, 8, 8)
    out = softmax_weighted_sum(logits, values)
    assert out.grad_fn is not None
    out.sum().backward()
    assert logits.grad is not None and float(logits.grad.abs().sum()) > 0


def sampling_inputs(seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    shapes = [(12, 16), (6, 8), (3, 4)]
    n, heads, head_dim, points = 2, 4, 8, 2
    levels, s = len(shapes), sum(h * w for h, w in shapes)
    q = 30
    value = torch.randn(n, s, heads, head_dim, generator=generator)
    references = torch.rand(q, 2, generator=generator)
    offsets = 3 * torch.randn(n, q, 2 * heads * levels * points, generator=generator)
    inverse = torch.tensor([[1 / w for _, w in shapes], [1 / h for h, _ in shapes]])
    logits = torch.randn(n, q, heads * levels * points, generator=generator)
    return value, shapes, references, offsets, inverse, logits, (heads, levels, points)


def test_attention_from_logits_equals_attention_from_locations_and_weights():
    value, shapes, references, offsets, inverse, logits, (heads, levels, points) = sampling_inputs()
    n, q = logits.shape[:2]
    scale = inverse.view(2, 1, levels, 1).expand(2, heads, levels, points).reshape(2, -1)
    locations = torch.addcmul(references.view(1, q, 2, 1), offsets.view(n, q, 2, -1), scale)
    locations = locations.view(n, q, 2, heads, levels, points).permute(0, 1, 3, 4, 5, 2)
    weights = softmax_last_dim(logits.view(n, q, heads, levels * points)).view(n, q, heads, levels, points)
    with compiled.disabled():
        expected = ms_deform_attn(value, shapes, locations, weights)
    with torch.no_grad():
        assert fused_inference_applies(value, offsets, logits, references)
        got = ms_deform_attn_from_logits(value, shapes, references, offsets, inverse, logits)
    assert got.shape == expected.shape == (n, q, value.shape[2] * value.shape[3])
    torch.testing.assert_close(got, expected, rtol=0, atol=1e-5)
    assert float(expected.abs().max()) > 0.1  # a control: most samples fall inside their level


def test_the_fused_path_is_not_taken_where_a_gradient_is_needed():
    value, _, references, offsets, _, logits, _ = sampling_inputs()
    assert not fused_inference_applies(value.requires_grad_(), offsets, logits, references)
    with torch.no_grad():
        assert fused_inference_applies(value, offsets, logits, references)
    with compiled.disabled(), torch.no_grad():
        assert not fused_inference_applies(value, offsets, logits, references)


def test_the_eval_network_with_the_inference_kernels_gives_the_pytorch_disparity():
    torch.manual_seed(0)
    model = EVMGDispNet(ModelConfig(preset="small")).eval()
    batch = random_batch(1, 48, 72, seed=3)
    with torch.no_grad():
        fused = model(batch)["disparity"]
        with compiled.disabled():
            reference = model(batch)["disparity"]
    assert float(reference.abs().max()) > 1, "a disparity of about 0 everywhere proves nothing"
    torch.testing.assert_close(fused, reference, rtol=0, atol=1e-3)
