"""Every operator of the network and the census loss on each device and dtype (``device_dtype``:
CPU float64 / float32 / bfloat16, CUDA where there is one), values and gradients against an
independent float64 reference on the CPU (explicit loops or plain tensor code written here, not the
package's operator), fed the same (rounded) inputs."""

from __future__ import annotations

import functools

import pytest
import torch
import torch.nn.functional as F

from conftest import dtype_tolerance
from evstereo.losses.census import census_transform
from evstereo.models.cost import correlation_volume
from evstereo.models.ops import modulated_deform_conv2d, ms_deform_attn
from test_deform_ops import deform_conv_reference, ms_deform_attn_reference


def attention_inputs(gen):
    shapes = [(6, 8), (3, 4), (2, 2)]
    tokens = sum(h * w for h, w in shapes)
    value = torch.randn(2, tokens, 2, 4, generator=gen, dtype=torch.float64)
    locations = torch.rand(2, 7, 2, len(shapes), 3, 2, generator=gen, dtype=torch.float64) * 1.2 - 0.1
    weights = torch.rand(2, 7, 2, len(shapes), 3, generator=gen, dtype=torch.float64)
    return (
        (value, locations, weights),
        lambda v, loc, w: ms_deform_attn(v, shapes, loc, w),
        lambda v, loc, w: ms_deform_attn_reference(v, shapes, loc, w),
    )


def deform_inputs(gen):
    x = torch.randn(2, 4, 7, 9, generator=gen, dtype=torch.float64)
    # Sampling points a fifth of a pixel or more from the pixel grid, where bilinear sampling has
    # kinks that a rounding (bfloat16 inputs, float32 coordinates) moves across.
    whole = torch.floor(1.5 * torch.randn(2, 2 * 2 * 9, 7, 9, generator=gen, dtype=torch.float64))
    offset = whole + 0.2 + 0.6 * torch.rand(whole.shape, generator=gen, dtype=torch.float64)
    mask = torch.rand(2, 2 * 9, 7, 9, generator=gen, dtype=torch.float64)
    weight = torch.randn(6, 2, 3, 3, generator=gen, dtype=torch.float64)

    settings = dict(stride=1, padding=2, dilation=2, groups=2, deformable_groups=2)

    def op(x, offset, mask, weight):
        return modulated_deform_conv2d(x, offset, mask, weight, None, **settings)

    def reference(x, offset, mask, weight):
        return deform_conv_reference(x, offset, mask, weight, None, **settings)

    return (x, offset, mask, weight), op, reference


def correlation_inputs(gen):
    left = torch.randn(2, 8, 5, 12, generator=gen, dtype=torch.float64)
    right = torch.randn(2, 8, 5, 12, generator=gen, dtype=torch.float64)
    return (
        (left, right),
        lambda a, b: correlation_volume(a, b, 6),
        lambda a, b: correlation_reference(a, b, 6),
    )


def correlation_reference(left, right, candidates):
    """C(d, y, x) = mean_c left(c, y, x) * right(c, y, x - d): the right view shifted by zero-padding."""
    width = left.shape[-1]
    shifted = [F.pad(right, (d, 0))[..., :width] for d in range(candidates)]
    return torch.stack([(left * r).mean(dim=1) for r in shifted], dim=1)


def census_inputs(gen):
    image = torch.rand(2, 1, 9, 11, generator=gen, dtype=torch.float64)
    return (image,), lambda im: census_transform(im, 2, 0.01), lambda im: census_reference(im, 2, 0.01)


def census_reference(image, radius, constant):
    """Sum over the window's neighbours (border replicated) of d / sqrt(d^2 + c) * 2^(|dy| + |dx|),
    d = neighbour - centre: every window gathered at once by ``unfold``."""
    _, _, height, width = image.shape
    size = 2 * radius + 1
    padded = F.pad(image, (radius,) * 4, mode="replicate")
    windows = F.unfold(padded, size).view(image.shape[0], size, size, height, width)
    offsets = torch.arange(-radius, radius + 1, dtype=image.dtype).abs()
    powers = 2.0 ** (offsets[:, None] + offsets[None, :])
    powers[radius, radius] = 0  # the centre is not its own neighbour
    difference = windows - image.view(image.shape[0], 1, 1, height, width)
    signs = difference / torch.sqrt(difference**2 + constant)
    return (signs * powers[None, :, :, None, None]).sum(dim=(1, 2)).unsqueeze(1)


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


@functools.cache
def reference_of(
    name: str, dtype: torch.dtype
) -> tuple[list[torch.Tensor], torch.Tensor, list[torch.Tensor]]:
    """The rounded float64 inputs, the upstream gradient and the independent reference's values
    and gradients (computed once per dtype: the explicit loops are slow)."""
    inputs, _, reference = OPERATORS[name](torch.Generator().manual_seed(0))
    inputs = [t.to(dtype).double() for t in inputs]  # the reference sees the inputs' rounding too
    upstream = torch.randn_like(reference(*inputs)).to(dtype).double()
    return inputs, upstream, values_and_gradients(reference, inputs, upstream)


@pytest.mark.parametrize("name", OPERATORS)
def test_operator_matches_an_independent_float64_reference(name, device_dtype):
    device, dtype = device_dtype
    _, op, _ = OPERATORS[name](torch.Generator().manual_seed(0))
    inputs, upstream, reference = reference_of(name, dtype)
    results = values_and_gradients(op, [t.to(device, dtype) for t in inputs], upstream)
    for what, got, expected in zip(["output", *range(len(inputs))], results, reference):
        assert got.device.type == device.type and got.dtype == dtype, what
        scale = float(expected.abs().max()) or 1.0
        torch.testing.assert_close(
            got.cpu().double(), expected, rtol=0, atol=dtype_tolerance(dtype) * scale, msg=f"{name}: {what}"
        )
