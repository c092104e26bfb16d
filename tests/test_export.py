"""ONNX export: the gather formulation of the deformable attention, ``evstereo export`` and
``predict --onnx`` (skipped without onnx, onnxscript and onnxruntime: ``pip install evstereo[onnx]``)."""

from __future__ import annotations

import importlib
import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from evstereo.cli import main
from evstereo.disparity_io import read_disparity_png
from evstereo.models.ops import export_mode, ms_deform_attn
from evstereo.models.ops.export import exporting

MISSING = [m for m in ("onnx", "onnxscript", "onnxruntime") if importlib.util.find_spec(m) is None]
needs_onnx = pytest.mark.skipif(
    bool(MISSING), reason=f"{', '.join(MISSING)} not installed (pip install evstereo[onnx])"
)


def attention_inputs(seed: int, spatial_shapes=((5, 7), (3, 4), (2, 2)), heads=2, points=3, head_dim=4):
    """float64 inputs with a third of the samples on pixel centres or cell edges (where bilinear
    sampling has kinks) and some outside the levels."""
    gen = torch.Generator().manual_seed(seed)
    levels = len(spatial_shapes)
    value = torch.randn(
        2, sum(h * w for h, w in spatial_shapes), heads, head_dim, generator=gen, dtype=torch.float64
    )
    shape = (2, 6, heads, levels, points, 2)
    locations = torch.rand(*shape, generator=gen, dtype=torch.float64) * 1.6 - 0.3
    size = torch.tensor([[w, h] for h, w in spatial_shapes], dtype=torch.float64).view(1, 1, 1, levels, 1, 2)
    on_grid = torch.randint(-2, 2 * 8 + 2, shape, generator=gen).double() / 2 / size
    pick = torch.rand(shape[:-1], generator=gen) < 1 / 3
    locations = torch.where(pick.unsqueeze(-1), on_grid, locations)
    weights = torch.rand(*shape[:-1], generator=gen, dtype=torch.float64)
    return value, list(spatial_shapes), locations, weights


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gather_formulation_equals_the_pytorch_one_in_values_and_gradients(seed):
    value, shapes, locations, weights = attention_inputs(seed)
    assert ((locations < 0) | (locations > 1)).any(), "some samples must lie outside the levels"
    results = []
    for implementation in ("pytorch", "gather"):
        inputs = [t.clone().requires_grad_() for t in (value, locations, weights)]
        out = ms_deform_attn(inputs[0], shapes, inputs[1], inputs[2], implementation=implementation)
        upstream = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed), dtype=out.dtype)
        results.append([out, *torch.autograd.grad(out, inputs, upstream)])
    for name, ours, theirs in zip(("output", "value", "locations", "weights"), *results):
        torch.testing.assert_close(ours, theirs, rtol=0, atol=1e-10, msg=name)


def test_export_mode_selects_the_gather_formulation(monkeypatch):
    attention_module = importlib.import_module("evstereo.models.ops.ms_deform_attn")

    calls = []
    original = attention_module.ms_deform_attn_gather
    monkeypatch.setattr(
        attention_module, "ms_deform_attn_gather", lambda *args: calls.append(1) or original(*args)
    )
    value, shapes, locations, weights = attention_inputs(3)
    ms_deform_attn(value, shapes, locations, weights)
    assert not calls and not exporting()
    with export_mode():
        assert exporting()
        ms_deform_attn(value, shapes, locations, weights)
    assert calls == [1] and not exporting()
