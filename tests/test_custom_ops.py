"""The numba CPU kernels as ``torch.library`` operators: their registrations (fake shapes, autograd)
pass ``torch.library.opcheck``, ``torch.compile`` calls them in one graph with eager's gradients, and
a compiled training step of the whole model equals the eager one (float64)."""

from __future__ import annotations

import copy
import importlib

import pytest
import torch

from evstereo.losses import LossConfig, census, compute_loss
from evstereo.models import cost, create_model, disparity, random_batch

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
        (  # locations and weights as views with other strides, as the model makes them
            attention._compiled_attention,
            lambda: (
                attention_inputs()[0].requires_grad_(),
                [s for shape in LEVELS for s in shape],
                *(
                    t.transpose(1, 2).contiguous().transpose(1, 2).requires_grad_()
                    for t in attention_inputs()[1:]
                ),
            ),
        ),
    ],
    ids=["correlation", "census", "ms_deform_attn", "ms_deform_attn_strided"],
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


def soft_argmax_in_the_volume_dtype(volume):
    probabilities = volume.softmax(dim=1)
    candidates = torch.arange(volume.shape[1], dtype=volume.dtype).view(1, -1, 1, 1)
    return (probabilities * candidates).sum(dim=1, keepdim=True)


@pytest.mark.slow
def test_a_compiled_training_step_has_the_eager_loss_outputs_and_gradients(monkeypatch):
    """One float64 training step of the ``small`` model through ``torch.compile`` (inductor) against
    eager: loss, outputs, every gradient and BatchNorm statistic within 1e-9."""
    monkeypatch.setattr(disparity, "soft_argmax", soft_argmax_in_the_volume_dtype)  # float32 otherwise
    torch._dynamo.reset()
    torch.manual_seed(0)
    model = create_model("small").double().train()
    with torch.no_grad():  # samples off pixel centres
        model.mga.layers[0].attention.sampling_offsets.weight.normal_(0, 0.3)
    eager_model = copy.deepcopy(model)
    batch = random_batch(2, 48, 72, max_disparity=20.0, valid_fraction=0.9, seed=0)
    batch = {k: v.double() if v.is_floating_point() else v for k, v in batch.items()}

    def step(network):
        outputs = network(batch)
        loss, _ = compute_loss(outputs, batch, LossConfig(), model.config.max_disparity)
        loss.backward()
        return [loss, outputs["disparity"], outputs["eaa_left"], *outputs["pyramid"]]

    compiled = step(torch.compile(model))
    eager = step(eager_model)
    tolerance = dict(rtol=1e-9, atol=1e-9)
    for a, b in zip(compiled, eager):
        torch.testing.assert_close(a, b, **tolerance)
    for (name, a), b in zip(model.named_buffers(), eager_model.buffers()):
        torch.testing.assert_close(a, b, **tolerance, msg=name)
    for (name, a), b in zip(model.named_parameters(), eager_model.parameters()):
        torch.testing.assert_close(a.grad, b.grad, **tolerance, msg=name)


def test_the_attention_backward_fake_has_the_kernel_strides_for_strided_inputs():
    """The kernel returns contiguous gradients whatever the strides of locations and weights; so must its fake."""
    value, locations, weights = attention_inputs()
    planes = value.transpose(1, 2).contiguous()
    strided = [t.transpose(1, 2).contiguous().transpose(1, 2) for t in (locations, weights)]
    grad_out = torch.randn(
        weights.shape[0], weights.shape[1], value.shape[2], value.shape[3], dtype=value.dtype
    )
    levels = [s for shape in LEVELS for s in shape]
    torch.library.opcheck(attention._compiled_attention_backward, (planes, levels, *strided, grad_out))
