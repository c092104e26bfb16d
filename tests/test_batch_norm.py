"""The fused BatchNorm + activation (compiled CPU kernels) against nn.BatchNorm2d and the activation."""

from __future__ import annotations

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F

from evstereo.models.layers import BatchNormAct2d
from evstereo.models.ops import compiled
from evstereo.models.ops.batch_norm import batch_norm_act


def reference(x, weight, bias, running_mean, running_var, negative_slope):
    y = F.batch_norm(x, running_mean, running_var, weight, bias, True, 0.1, 1e-5)
    if negative_slope is None:
        return y
    return F.relu(y) if negative_slope == 0 else F.leaky_relu(y, negative_slope)


CASES = [
    dict(shape=(2, 8, 5, 6), slope=0.1, affine=True),  # 16-wide kernel rows (2 pixels each)
    dict(shape=(2, 4, 3, 5), slope=0.0, affine=True),  # 30 pixels: 4 do not fill 16-wide rows
    dict(shape=(3, 12, 4, 4), slope=None, affine=True),  # 48-wide rows
    dict(shape=(2, 3, 5, 7), slope=0.2, affine=False),  # rows of 3 (odd pixel count)
    dict(shape=(1, 32, 2, 3), slope=None, affine=False),
]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_compiled_batch_norm_act_matches_pytorch(case, dtype):
    gen = torch.Generator().manual_seed(0)
    channels = case["shape"][1]
    # A large common offset: the statistics must not cancel catastrophically.
    x = (torch.randn(case["shape"], generator=gen, dtype=dtype) * 2 + 50).contiguous(
        memory_format=torch.channels_last
    )
    weight = torch.rand(channels, generator=gen, dtype=dtype) + 0.5 if case["affine"] else None
    bias = torch.randn(channels, generator=gen, dtype=dtype) if case["affine"] else None
    upstream = torch.randn(case["shape"], generator=gen, dtype=dtype)
    results = []
    for fast in (True, False):
        inputs = [t.clone().requires_grad_() for t in (x, weight, bias) if t is not None]
        stats = [torch.rand(channels, generator=torch.Generator().manual_seed(1), dtype=dtype) for _ in "mv"]
        args = (inputs[0], *(inputs[1:] if case["affine"] else (None, None)), *stats)
        if fast:
            out = batch_norm_act(*args, 0.1, 1e-5, case["slope"])
        else:
            with compiled.disabled():
                out = reference(*args, case["slope"])
        results.append([out, *torch.autograd.grad(out, inputs, upstream), *stats])
    tolerance = dict(rtol=1e-4, atol=1e-4) if dtype == torch.float32 else dict(rtol=1e-10, atol=1e-10)
    for a, b in zip(*results):
        torch.testing.assert_close(a, b, **tolerance)


def test_compiled_batch_norm_act_takes_channels_first_inputs_through_pytorch():
    x = torch.randn(2, 8, 4, 5, dtype=torch.float64, requires_grad=True)
    out = batch_norm_act(x, None, None, None, None, 0.1, 1e-5, 0.1)
    torch.testing.assert_close(out, reference(x, None, None, None, None, 0.1))
    assert out.grad_fn.name() != "_CompiledBatchNormActBackward"


def test_nan_in_the_input_reaches_the_output():
    x = torch.randn(2, 8, 4, 4).contiguous(memory_format=torch.channels_last)
    x[0, 0, 0, 0] = float("nan")
    assert torch.isnan(batch_norm_act(x, None, None, None, None, 0.1, 1e-5, 0.1)[:, 0]).all()


@pytest.mark.parametrize("slope", [None, 0.0, 0.1])
def test_batch_norm_act_module_is_batch_norm_then_activation_and_shares_its_state(slope):
    torch.manual_seed(0)
    fused = BatchNormAct2d(8, slope).double()
    plain = nn.BatchNorm2d(8).double()
    plain.load_state_dict(fused.state_dict())
    activation = nn.Identity() if slope is None else nn.LeakyReLU(slope)
    x = torch.randn(2, 8, 6, 7, dtype=torch.float64).contiguous(memory_format=torch.channels_last)
    for _ in range(2):  # training: batch statistics, running statistics updated alike
        torch.testing.assert_close(fused(x), activation(plain(x)))
    for name, value in plain.state_dict().items():
        torch.testing.assert_close(fused.state_dict()[name], value, msg=name)
    fused.eval(), plain.eval()
    torch.testing.assert_close(fused(x), activation(plain(x)))
