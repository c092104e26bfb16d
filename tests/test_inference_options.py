"""How predict runs the network: BatchNorm folded, bf16 autocast, the allocator setting."""

from __future__ import annotations

import copy
import platform
import subprocess
import sys
import warnings

import pytest
import torch

from evstereo.inference.predictor import InferenceModel
from evstereo.models import create_model, random_batch
from evstereo.models.folding import fold_batchnorm


def model_with_trained_statistics(**overrides) -> torch.nn.Module:
    """The small model with BatchNorm statistics and affine parameters far from their initial values
    (fresh ones would make folding an identity)."""
    torch.manual_seed(0)
    model = create_model("small", **overrides)
    generator = torch.Generator().manual_seed(1)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.5, 0.5, generator=generator)
            module.running_var.uniform_(0.5, 2.0, generator=generator)
            if module.affine:
                module.weight.data.uniform_(0.5, 1.5, generator=generator)
                module.bias.data.uniform_(-0.2, 0.2, generator=generator)
    return model.eval()


@pytest.mark.parametrize("overrides", [{}, {"use_eaa": False, "use_mga": False}], ids=["small", "ablated"])
def test_folding_batchnorm_keeps_the_disparity(overrides):
    model = model_with_trained_statistics(**overrides)
    folded = copy.deepcopy(model)
    count = fold_batchnorm(folded)
    norms = sum(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert count > 50 and norms < 10  # what is left: SPADE's and those after deformable convolutions
    batch = random_batch(1, 48, 72)
    with torch.no_grad():
        expected, got = model(batch)["disparity"], folded(batch)["disparity"]
    assert expected.abs().max() > 1.0
    assert torch.allclose(got, expected, atol=1e-4, rtol=0)
    assert all(
        m.weight.is_contiguous(memory_format=torch.channels_last)
        for m in folded.modules()
        if isinstance(m, torch.nn.Conv2d)
    )


def test_folding_refuses_a_model_with_a_module_in_training_mode():
    with pytest.raises(ValueError, match="needs a model in eval mode"):
        fold_batchnorm(create_model("small").train())
    model = create_model("small").eval()
    model.refinement.train()
    with pytest.raises(ValueError, match="needs a model in eval mode"):
        fold_batchnorm(model)


def test_bf16_gives_float32_disparity_close_to_fp32():
    model = model_with_trained_statistics()
    batch = random_batch(1, 24, 48)
    device = torch.device("cpu")
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # emulated bfloat16 on CPUs without it is slow, and says so
        fp32 = InferenceModel(model, device, "fp32")(batch)["disparity"]
        bf16 = InferenceModel(model, device, "bf16")(batch)["disparity"]
    assert bf16.dtype == torch.float32
    assert 0 < (bf16 - fp32).abs().mean() < 1.0


def test_an_unknown_precision_is_refused():
    with pytest.raises(ValueError, match=r"precision \(--precision\) must be one of fp32, bf16, got 'fp16'"):
        InferenceModel(create_model("small").eval(), torch.device("cpu"), "fp16")


def test_keeping_freed_memory_is_set_where_the_c_library_is_glibc():
    """In a process of its own (the setting is process-wide): set once, and tensors still work."""
    script = (
        "import torch; from evstereo.inference.allocator import keep_freed_memory as keep\n"
        "kept = keep(); assert keep() is kept\n"
        "for _ in range(3): assert float(torch.ones(4096, 4096).sum()) == 4096 * 4096\n"
        "print(kept)"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == str(platform.libc_ver()[0] == "glibc")
