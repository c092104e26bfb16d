"""Every operator of the network and the census loss on each device and dtype (``device_dtype``:
CPU float64 / float32 / bfloat16, CUDA where there is one), values and gradients against the same
operator in float64 on the CPU, fed the same (rounded) inputs."""

from __future__ import annotations

import pytest
import torch

from conftest import dtype_tolerance
from evstereo.losses.census import census_transform
from evstereo.models.cost import correlation_volume
from evstereo.models.ops import modulated_deform_conv2d, ms_deform_attn


def attention_inputs(gen):
    shapes = [(6, 8), (3, 4), (2, 2)]
    tokens = sum(h * w for h, w in shapes)
    value = torch.randn(2, tokens, 2, 4, generator=gen, dtype=torch.float64)
    locations = torch.rand(2, 7, 2, len(shapes), 3, 2, generator=gen, dtype=torch.float64) * 1.2 - 0.1
    weights = torch.rand(2, 7, 2, len(shapes), 3, generator=gen, dtype=torch.float64)
    return (value, locations, weights), lambda v, loc, w: ms_deform_attn(v, shapes, loc, w)


def deform_inputs(gen):
    x = torch.randn(2, 4, 7, 9, generator=gen, dtype=torch.float64)
    # Sampling points a fifth of a pixel or more from the pixel grid, where bilinear sampling has
    # kinks that a rounding (bfloat16 inputs, float32 coordinates) moves across.
    whole = torch.floor(1.5 * torch.randn(2, 2 * 2 * 9, 7, 9, generator=gen, dtype=torch.float64))
    offset = whole + 0.2 + 0.6 * torch.rand(whole.shape, generator=gen, dtype=torch.float64)
    mask = torch.rand(2, 2 * 9, 7, 9, generator=gen, dtype=torch.float64)
    weight = torch.randn(6, 2, 3, 3, generator=gen, dtype=torch.float64)

    def op(x, offset, mask, weight):
        return modulated_deform_conv2d(
            x, offset, mask, weight, None, stride=1, padding=2, dilation=2, groups=2, deformable_groups=2
        )

    return (x, offset, mask, weight), op


def correlation_inputs(gen):
    left = torch.randn(2, 8, 5, 12, generator=gen, dtype=torch.float64)
    right = torch.randn(2, 8, 5, 12, generator=gen, dtype=torch.float64)
    return (left, right), lambda a, b: correlation_volume(a, b, 6)


def census_inputs(gen):
    image = torch.rand(2, 1, 9, 11, generator=gen, dtype=torch.float64)
    return (image,), lambda im: census_transform(im, 2, 0.01)


OPERATORS = {
    "ms_deform_attn": attention_inputs,
    "modulated_deform_conv2d": deform_inputs,
    "correlation_volume": correlation_inputs,
    "census_transform": census_inputs,
}


def values_and_gradients(op, inputs, upstream):
    inputs = [t.detach().requires_grad_() for t in inputs]
    out = op(*inputs)
    grads = torch.autograd.grad(out, inputs, upstream.to(out.device, out.dtype))
    return [out.detach(), *grads]


@pytest.mark.parametrize("name", OPERATORS)
def test_operator_matches_float64_on_the_cpu(name, device_dtype):
    device, dtype = device_dtype
    inputs, op = OPERATORS[name](torch.Generator().manual_seed(0))
    inputs = [t.to(dtype).double() for t in inputs]  # the reference sees the inputs' rounding too
    upstream = torch.randn_like(op(*inputs)).to(dtype).double()
    reference = values_and_gradients(op, inputs, upstream)
    results = values_and_gradients(op, [t.to(device, dtype) for t in inputs], upstream)
    for what, got, expected in zip(["output", *range(len(inputs))], results, reference):
        assert got.device.type == device.type and got.dtype == dtype, what
        scale = float(expected.abs().max()) or 1.0
        torch.testing.assert_close(
            got.cpu().double(), expected, rtol=0, atol=dtype_tolerance(dtype) * scale, msg=f"{name}: {what}"
        )
