"""The plain-PyTorch deformable operators against slow, explicit-loop references (float64)."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from evstereo.models.mga import reference_points
from evstereo.models.ops import ModulatedDeformConv2d, modulated_deform_conv2d, ms_deform_attn


def bilinear(image: torch.Tensor, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """(C, H, W) image at pixel coordinates (y, x) (0-dim tensors); zero outside, corner by corner."""
    _, height, width = image.shape
    y0, x0 = math.floor(y.item()), math.floor(x.item())
    result = image.new_zeros(image.shape[0])
    for yy, wy in ((y0, 1 - (y - y0)), (y0 + 1, y - y0)):
        for xx, wx in ((x0, 1 - (x - x0)), (x0 + 1, x - x0)):
            if 0 <= yy < height and 0 <= xx < width:
                result = result + wy * wx * image[:, yy, xx]
    return result


def deform_conv_reference(
    x, offset, mask, weight, bias, stride, padding, dilation, groups, deformable_groups
):
    b, c_in, _, _ = x.shape
    c_out, c_per_group, kh, kw = weight.shape
    _, _, h_out, w_out = offset.shape
    channels_per_dgroup = c_in // deformable_groups
    out = x.new_zeros(b, c_out, h_out, w_out)
    for n in range(b):
        for i in range(h_out):
            for j in range(w_out):
                columns = x.new_zeros(c_in, kh * kw)
                for g in range(deformable_groups):
                    channels = slice(g * channels_per_dgroup, (g + 1) * channels_per_dgroup)
                    for ki in range(kh):
                        for kj in range(kw):
                            k = ki * kw + kj
                            dy = offset[n, 2 * (g * kh * kw + k), i, j]
                            dx = offset[n, 2 * (g * kh * kw + k) + 1, i, j]
                            py = i * stride - padding + ki * dilation + dy
                            px = j * stride - padding + kj * dilation + dx
                            sample = bilinear(x[n, channels], py, px) * mask[n, g * kh * kw + k, i, j]
                            columns = columns.index_put(
                                (torch.arange(channels.start, channels.stop), torch.tensor(k)), sample
                            )
                for group in range(groups):
                    outs = slice(group * c_out // groups, (group + 1) * c_out // groups)
                    ins = columns[group * c_per_group : (group + 1) * c_per_group].reshape(-1)
                    out[n, outs, i, j] = weight[outs].reshape(c_out // groups, -1) @ ins
    if bias is not None:
        out = out + bias.view(1, -1, 1, 1)
    return out


def ms_deform_attn_reference(value, spatial_shapes, locations, weights):
    n, _, heads, head_dim = value.shape
    _, num_queries, _, levels, points, _ = locations.shape
    starts = [0]
    for h, w in spatial_shapes:
        starts.append(starts[-1] + h * w)
    out = value.new_zeros(n, num_queries, heads, head_dim)
    for b in range(n):
        for q in range(num_queries):
            for m in range(heads):
                for lvl, (h, w) in enumerate(spatial_shapes):
                    level = value[b, starts[lvl] : starts[lvl + 1], m].t().reshape(head_dim, h, w)
                    for p in range(points):
                        x = locations[b, q, m, lvl, p, 0] * w - 0.5
                        y = locations[b, q, m, lvl, p, 1] * h - 0.5
                        out[b, q, m] = out[b, q, m] + weights[b, q, m, lvl, p] * bilinear(level, y, x)
    return out.reshape(n, num_queries, heads * head_dim)


DEFORM_CASES = [
    dict(stride=1, padding=1, dilation=1, groups=1, deformable_groups=1, kernel=3),
    dict(stride=1, padding=2, dilation=2, groups=2, deformable_groups=2, kernel=3),
    dict(stride=2, padding=2, dilation=2, groups=1, deformable_groups=2, kernel=3),
    dict(stride=1, padding=0, dilation=1, groups=2, deformable_groups=1, kernel=1),
]


def random_deform_inputs(case, seed=0, c_in=4, c_out=4, size=(5, 6)):
    gen = torch.Generator().manual_seed(seed)
    k = case["kernel"]
    h, w = size
    h_out = (h + 2 * case["padding"] - case["dilation"] * (k - 1) - 1) // case["stride"] + 1
    w_out = (w + 2 * case["padding"] - case["dilation"] * (k - 1) - 1) // case["stride"] + 1
    g = case["deformable_groups"]
    x = torch.randn(2, c_in, h, w, generator=gen, dtype=torch.float64)
    offset = 2.5 * torch.randn(2, 2 * g * k * k, h_out, w_out, generator=gen, dtype=torch.float64)
    mask = torch.rand(2, g * k * k, h_out, w_out, generator=gen, dtype=torch.float64)
    weight = torch.randn(c_out, c_in // case["groups"], k, k, generator=gen, dtype=torch.float64)
    bias = torch.randn(c_out, generator=gen, dtype=torch.float64)
    return x, offset, mask, weight, bias


def op_kwargs(case):
    return {key: case[key] for key in ("stride", "padding", "dilation", "groups", "deformable_groups")}


@pytest.mark.parametrize("case", DEFORM_CASES)
def test_deform_conv_matches_explicit_loops_values_and_gradients(case):
    inputs = [t.requires_grad_() for t in random_deform_inputs(case)]
    fast = modulated_deform_conv2d(*inputs, **op_kwargs(case))
    slow = deform_conv_reference(*inputs, **op_kwargs(case))
    torch.testing.assert_close(fast, slow, rtol=0, atol=1e-8)
    upstream = torch.randn_like(fast)
    fast_grads = torch.autograd.grad(fast, inputs, upstream)
    slow_grads = torch.autograd.grad(slow, inputs, upstream)
    for name, a, b in zip(("x", "offset", "mask", "weight", "bias"), fast_grads, slow_grads):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-8, msg=f"gradient of {name}")


def test_deform_conv_passes_gradcheck():
    case = DEFORM_CASES[1]
    inputs = [t.requires_grad_() for t in random_deform_inputs(case, seed=1, size=(4, 4))]
    assert torch.autograd.gradcheck(lambda *a: modulated_deform_conv2d(*a, **op_kwargs(case)), inputs)


@pytest.mark.parametrize("case", DEFORM_CASES)
def test_deform_conv_with_zero_offsets_and_unit_mask_is_a_convolution(case):
    x, offset, mask, weight, bias = random_deform_inputs(case, seed=2, c_in=4, c_out=6, size=(7, 9))
    out = modulated_deform_conv2d(
        x, torch.zeros_like(offset), torch.ones_like(mask), weight, bias, **op_kwargs(case)
    )
    conv = F.conv2d(x, weight, bias, case["stride"], case["padding"], case["dilation"], case["groups"])
    torch.testing.assert_close(out, conv, rtol=0, atol=1e-10)


def test_deform_conv_module_starts_as_the_same_convolution():
    layer = ModulatedDeformConv2d(4, 6, stride=2, dilation=2, groups=2, deformable_groups=2).double()
    x = torch.randn(2, 4, 9, 11, dtype=torch.float64)
    conv = F.conv2d(x, layer.weight, None, stride=2, padding=2, dilation=2, groups=2)
    torch.testing.assert_close(layer(x), conv, rtol=0, atol=1e-10)


def test_deform_conv_module_reads_each_group_offsets_from_its_own_channels():
    layer = ModulatedDeformConv2d(4, 4, deformable_groups=2).double()
    with torch.no_grad():
        layer.offset_mask.weight.normal_()
    x = torch.randn(1, 4, 6, 6, dtype=torch.float64)
    changed = x.clone()
    changed[:, 2:] += 1  # only the second deformable group's channels
    offsets = layer.offset_mask(x).view(1, 2, 27, 6, 6)
    offsets_changed = layer.offset_mask(changed).view(1, 2, 27, 6, 6)
    torch.testing.assert_close(offsets[:, 0], offsets_changed[:, 0])
    assert not torch.allclose(offsets[:, 1], offsets_changed[:, 1])


def random_attention_inputs(seed=0, spatial_shapes=((3, 4), (2, 3), (1, 2)), heads=2, points=2, head_dim=3):
    gen = torch.Generator().manual_seed(seed)
    s = sum(h * w for h, w in spatial_shapes)
    levels = len(spatial_shapes)
    value = torch.randn(2, s, heads, head_dim, generator=gen, dtype=torch.float64)
    # Some points fall outside the levels, to exercise the zero padding.
    locations = torch.rand(2, 5, heads, levels, points, 2, generator=gen, dtype=torch.float64) * 1.4 - 0.2
    weights = torch.rand(2, 5, heads, levels, points, generator=gen, dtype=torch.float64)
    return value, list(spatial_shapes), locations, weights


ATTENTION_PATHS = [
    dict(implementation="compiled"),
    *(dict(implementation="pytorch", queries_per_chunk=chunk) for chunk in (1, 3, 4096)),
]


@pytest.mark.parametrize("path", ATTENTION_PATHS)
def test_ms_deform_attn_matches_explicit_loops_values_and_gradients(path):
    value, shapes, locations, weights = random_attention_inputs()
    inputs = [t.requires_grad_() for t in (value, locations, weights)]
    fast = ms_deform_attn(inputs[0], shapes, inputs[1], inputs[2], **path)
    slow = ms_deform_attn_reference(inputs[0], shapes, inputs[1], inputs[2])
    torch.testing.assert_close(fast, slow, rtol=0, atol=1e-8)
    upstream = torch.randn_like(fast)
    fast_grads = torch.autograd.grad(fast, inputs, upstream)
    slow_grads = torch.autograd.grad(slow, inputs, upstream)
    for name, a, b in zip(("value", "locations", "weights"), fast_grads, slow_grads):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-8, msg=f"gradient of {name}")


@pytest.mark.parametrize(
    "path", [dict(implementation="compiled"), dict(queries_per_chunk=4, implementation="pytorch")]
)
def test_ms_deform_attn_passes_gradcheck(path):
    value, shapes, locations, weights = random_attention_inputs(seed=3)
    inputs = [t.requires_grad_() for t in (value, locations, weights)]
    assert torch.autograd.gradcheck(lambda v, loc, w: ms_deform_attn(v, shapes, loc, w, **path), inputs)


@pytest.mark.parametrize("implementation", ["compiled", "pytorch"])
def test_ms_deform_attn_computes_half_precision_in_float32(implementation):
    value, shapes, locations, weights = (
        t.float() if torch.is_tensor(t) else t for t in random_attention_inputs()
    )
    reference = ms_deform_attn(value, shapes, locations, weights, implementation=implementation)
    halves = (value.bfloat16(), shapes, locations.bfloat16(), weights.bfloat16())
    out = ms_deform_attn(*halves, implementation=implementation)
    assert out.dtype == torch.bfloat16
    torch.testing.assert_close(out.float(), reference, rtol=0.05, atol=0.05)


def test_ms_deform_attn_compiled_kernels_accept_strided_locations_and_keep_torch_threads():
    value, shapes, locations, weights = (
        t.float() if torch.is_tensor(t) else t for t in random_attention_inputs(seed=6)
    )
    strided = locations.permute(5, 0, 1, 2, 3, 4).contiguous().permute(1, 2, 3, 4, 5, 0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        out = ms_deform_attn(value, shapes, strided, weights, implementation="compiled")
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(threads)
    reference = ms_deform_attn(value, shapes, locations, weights, implementation="pytorch")
    torch.testing.assert_close(out, reference, rtol=1e-5, atol=1e-5)


def test_ms_deform_attn_names_a_bad_implementation():
    value, shapes, locations, weights = random_attention_inputs()
    with pytest.raises(ValueError, match="implementation must be one of"):
        ms_deform_attn(value, shapes, locations, weights, implementation="cuda")


def test_ms_deform_attn_rejects_inconsistent_shapes():
    value, shapes, locations, weights = random_attention_inputs()
    with pytest.raises(ValueError, match="do not add up"):
        ms_deform_attn(value, [(3, 4), (2, 3), (1, 1)], locations, weights)
    with pytest.raises(ValueError, match="spatial shapes for"):
        ms_deform_attn(value, shapes[:2], locations, weights)


@pytest.mark.parametrize("implementation", ["compiled", "pytorch"])
def test_ms_deform_attn_gradient_of_one_input_alone_matches(implementation):
    value, shapes, locations, weights = random_attention_inputs(seed=4)
    inputs = [t.clone().requires_grad_() for t in (value, locations, weights)]
    upstream = torch.randn(2, 5, 6, dtype=torch.float64)

    def attend(v, loc, w):
        return ms_deform_attn(v, shapes, loc, w, implementation=implementation)

    all_grads = torch.autograd.grad(attend(*inputs), inputs, upstream)
    for i in range(3):
        args = [t.detach().requires_grad_(j == i) for j, t in enumerate(inputs)]
        (alone,) = torch.autograd.grad(attend(*args), [args[i]], upstream)
        torch.testing.assert_close(alone, all_grads[i], rtol=0, atol=1e-12)


def test_deform_conv_module_accepts_channels_last_tensors():
    layer = ModulatedDeformConv2d(4, 6, deformable_groups=2).double()
    x = torch.randn(2, 4, 7, 9, dtype=torch.float64)
    expected = layer(x)
    layer = layer.to(memory_format=torch.channels_last)
    torch.testing.assert_close(layer(x.contiguous(memory_format=torch.channels_last)), expected)


def test_deform_conv_computes_half_precision_in_float32():
    case = DEFORM_CASES[1]
    x, offset, mask, weight, bias = (t.float() for t in random_deform_inputs(case, seed=5, size=(9, 11)))
    reference = modulated_deform_conv2d(x, offset, mask, weight, bias, **op_kwargs(case))
    halves = [t.bfloat16() for t in (x, offset, mask, weight, bias)]
    out = modulated_deform_conv2d(*halves, **op_kwargs(case))
    assert out.dtype == torch.bfloat16
    torch.testing.assert_close(out.float(), reference, rtol=0.05, atol=0.3)


def test_ms_deform_attn_paths_agree_on_samples_at_pixel_centres():
    """At initialisation every sample lies on a pixel centre, where bilinear sampling has a kink:
    both paths must pick the same cell (grid_sample's arithmetic), or their location gradients differ."""
    shapes = [(12, 16), (6, 8), (3, 4)]
    heads, levels, points, head_dim = 4, len(shapes), 2, 8
    gen = torch.Generator().manual_seed(7)
    references = torch.cat([reference_points(h, w) for h, w in shapes])
    queries = references.shape[0]
    pixels = torch.randint(-2, 3, (1, queries, heads, levels, points, 2), generator=gen).float()
    per_pixel = torch.tensor([[1 / w, 1 / h] for h, w in shapes]).view(1, 1, 1, levels, 1, 2)
    locations = (references.view(1, queries, 1, 1, 1, 2) + pixels * per_pixel).expand(2, -1, -1, -1, -1, -1)
    value = torch.randn(2, sum(h * w for h, w in shapes), heads, head_dim, generator=gen)
    weights = torch.rand(2, queries, heads, levels, points, generator=gen)
    upstream = torch.randn(2, queries, heads * head_dim, generator=gen)
    results = []
    for implementation in ("compiled", "pytorch"):
        inputs = [t.clone().requires_grad_() for t in (value, locations, weights)]
        out = ms_deform_attn(inputs[0], shapes, inputs[1], inputs[2], implementation=implementation)
        results.append([out, *torch.autograd.grad(out, inputs, upstream)])
    for name, a, b in zip(("output", "value", "locations", "weights"), *results):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5 * float(b.detach().abs().max()), msg=name)
