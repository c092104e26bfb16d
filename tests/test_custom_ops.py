"""The numba CPU kernels as ``torch.library`` operators: their registrations (fake shapes, autograd)
pass ``torch.library.opcheck``, and ``torch.compile`` calls them in one graph with eager's gradients."""

from __future__ import annotations

import importlib

import pytest
import torch

from evstereo.losses import census
from evstereo.models import cost

# the package exports the function under the module's name
attention = importlib.import_module("evstereo.models.ops.ms_deform_attn")

LEVELS = [(3, 4), (2, 2)]


def attention_inputs(dtype=torch.float64):
    generator = torch.Generator().manual_seed(0)
    n, heads, head_dim, queries, points = 2, 2, 3, 5, 2
    tokens = sum(h * w for h, w in LEVELS)
    value = torch.randn(n, tokens, heads, head_dim, generator=generator, dtype=dtype)
    locations = torch.rand(n, queries, heads, len(LEVELS), points, 2, generator=generator, dtype=dtype)
    weights = torch.rand(n, queries, heads, len(LEVELS), points, generator=generator, dtype=dtype)
    return value, locations, weights


def features(*shape):
    generator = torch.Generator().manual_seed(1)
    return torch.randn(*shape, generator=generator, dtype=torch.float64).requires_grad_()


@pytest.mark.parametrize(
    "op, args",
    [
        (cost._correlation, lambda: (features(2, 3, 4, 9), features(2, 3, 4, 9), 4)),
        (census._census, lambda: (features(2, 1, 6, 7), 2, 0.1)),
        (
            attention._compiled_attention,
            lambda: (
                attention_inputs()[0].requires_grad_(),
                [s for shape in LEVELS for s in shape],
                *(t.requires_grad_() for t in attention_inputs()[1:]),
            ),
        ),
    ],
    ids=["correlation", "census", "ms_deform_attn"],
)
def test_the_operators_pass_opcheck(op, args):
    torch.library.opcheck(op, args())


def kernel_chain(left, right, value, locations, weights):
    """A scalar through all three operators (and a little arithmetic between them)."""
    volume = cost.correlation_volume(left, right, 4)
    codes = census.census_transform(volume.mean(dim=1, keepdim=True), 2, 0.1)
    sampled = attention.ms_deform_attn(value, LEVELS, locations, weights)
    return codes.square().mean() + sampled.sin().sum()


@pytest.mark.slow
def test_torch_compile_calls_the_kernels_without_a_graph_break_and_keeps_the_gradients():
    torch._dynamo.reset()
    inputs = [features(2, 3, 8, 12), features(2, 3, 8, 12), *(t.requires_grad_() for t in attention_inputs())]
    eager = kernel_chain(*inputs)
    eager_grads = torch.autograd.grad(eager, inputs)
    compiled = torch.compile(kernel_chain, fullgraph=True)(*inputs)  # fullgraph: a graph break fails
    compiled_grads = torch.autograd.grad(compiled, inputs)
    torch.testing.assert_close(compiled, eager, rtol=1e-12, atol=1e-12)
    for a, b in zip(compiled_grads, eager_grads):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
