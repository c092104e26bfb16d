"""The assembled network: output contract, ablation variants, gradients, determinism."""

from __future__ import annotations

import copy

import pytest
import torch

from evstereo.losses import LossConfig, compute_loss
from evstereo.models import create_model, disparity, random_batch
from evstereo.models.ops import compiled

VARIANTS = {
    "full": {},
    "without_eaa": {"use_eaa": False},
    "without_mga": {"use_mga": False},
    "without_eaa_and_mga": {"use_eaa": False, "use_mga": False},
    "local_head_convex_upsampling": {"disparity_head": "local", "upsampling": "convex"},
}


def small_batch(b=2, h=24, w=40, seed=0):
    return random_batch(b, h, w, max_disparity=20.0, valid_fraction=0.9, seed=seed)


@pytest.mark.parametrize("size", [(24, 48), (37, 53), (13, 29)])
def test_outputs_have_the_input_size_whatever_it_is(size):
    h, w = size
    model = create_model("small")
    batch = small_batch(2, h, w)
    model.train()
    out = model(batch)
    for key in ("disparity", "eaa_left", "eaa_right"):
        assert out[key].shape == (2, 1, h, w), key
    assert [tuple(p.shape) for p in out["pyramid"]] == [
        (2, 1, -(-h // s), -(-w // s)) for s in (12, 6, 3, 2, 1)
    ]
    assert out["pyramid_strides"] == (12, 6, 3, 2, 1)
    torch.testing.assert_close(out["pyramid"][-1], out["disparity"])
    model.eval()
    with torch.no_grad():
        out = model(batch)
    assert set(out) == {"disparity", "eaa_left", "eaa_right"}
    assert out["disparity"].shape == (2, 1, h, w)


@pytest.mark.parametrize("inference", ["soft", "wta"])
def test_eval_mode_is_deterministic(inference):
    torch.manual_seed(0)
    model = create_model("small", inference=inference, mga_dropout=0.5).eval()
    batch = small_batch(1, 24, 48)
    with torch.no_grad():
        first, second = model(batch), model(batch)
    for key in first:
        assert torch.equal(first[key], second[key]), key
        assert torch.isfinite(first[key]).all(), key
        assert (first["disparity"] >= 0).all()


def test_winner_take_all_is_used_only_at_inference():
    torch.manual_seed(0)
    soft = create_model("small").eval()
    wta = create_model("small", inference="wta").eval()
    wta.load_state_dict(soft.state_dict())
    batch = small_batch(1, 24, 48)
    with torch.no_grad():
        assert not torch.equal(soft(batch)["disparity"], wta(batch)["disparity"])
    soft.train()
    wta.train()
    torch.manual_seed(1)
    soft_out = soft(batch)["pyramid"][0]
    torch.manual_seed(1)
    torch.testing.assert_close(wta(batch)["pyramid"][0], soft_out)


def perturb_parameters(model, scale=0.05, seed=0):
    """Move every parameter off its initial value, so none sits behind a zero-initialised gate."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=gen) * scale)


@pytest.mark.parametrize("variant", VARIANTS)
def test_every_parameter_receives_a_finite_gradient(variant):
    torch.manual_seed(0)
    model = create_model("small", **VARIANTS[variant]).train()
    batch = small_batch()
    loss_config = LossConfig(census_weight=0.1, distribution_weight=0.5)

    total, _ = compute_loss(model(batch), batch, loss_config, 48)
    total.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, f"{name} got no gradient"
        assert torch.isfinite(p.grad).all(), f"{name} has a non-finite gradient"

    # Off the initial values (zero-initialised gates open), every parameter is on an active path.
    model.zero_grad()
    perturb_parameters(model)
    total, _ = compute_loss(model(batch), batch, loss_config, 48)
    assert torch.isfinite(total)
    total.backward()
    silent = [name for name, p in model.named_parameters() if not p.grad.abs().sum() > 0]
    assert not silent, f"parameters with a zero gradient: {silent}"


def test_variants_build_from_the_same_modules():
    names = {
        v: {n.split(".")[0] for n, _ in create_model("small", **o).named_parameters()}
        for v, o in VARIANTS.items()
    }
    assert names["full"] == {"eaa", "features", "mga", "aggregation", "refinement"}
    assert names["without_mga"] == names["full"] - {"mga"}
    full_eaa = {n for n, _ in create_model("small").eaa.named_parameters()}
    plain_eaa = {n for n, _ in create_model("small", use_eaa=False).eaa.named_parameters()}
    assert {n for n in full_eaa if ".modulation." not in n} == {
        n for n in plain_eaa if ".modulation." not in n
    }
    assert any(".modulation.gamma_beta." in n for n in full_eaa)
    assert {n.split(".modulation.")[1] for n in plain_eaa if ".modulation." in n} == {
        "norm.weight",
        "norm.bias",
    }


def test_the_census_loss_sends_a_gradient_into_the_eaa_weights():
    torch.manual_seed(0)
    model = create_model("small").train()
    batch = small_batch()
    outputs = model(batch)
    only_census = LossConfig(census_weight=1.0, pyramid_weights=(0.0, 0.0, 0.0, 0.0, 0.0))
    total, parts = compute_loss(outputs, batch, only_census, 48)
    torch.testing.assert_close(total, parts["census"])
    total.backward()
    eaa_grads = {name: p.grad for name, p in model.eaa.named_parameters()}
    assert eaa_grads["to_weights.weight"].abs().sum() > 0
    assert sum(g.abs().sum() for g in eaa_grads.values() if g is not None) > 0
    later = [p.grad for n, p in model.named_parameters() if not n.startswith("eaa.")]
    assert all(g is None or g.abs().sum() == 0 for g in later)


def test_the_model_never_needs_the_ground_truth():
    model = create_model("small").train()
    batch = small_batch()
    del batch["disparity"], batch["valid"]
    assert model(batch)["disparity"].shape == (2, 1, 24, 40)


def test_disparities_stay_float32_under_bfloat16_autocast():
    model = create_model("small").train()
    batch = small_batch(1, 24, 48)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(batch)
        total, _ = compute_loss(out, batch, LossConfig(), 48)
    assert out["disparity"].dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in out["pyramid"])
    assert torch.isfinite(total)
    total.backward()


def test_random_batch_follows_the_input_contract_and_its_seed():
    batch = random_batch(2, 16, 24, num_channels=6, max_disparity=30.0, valid_fraction=0.5, seed=3)
    assert batch["left_mes"].shape == (2, 6, 16, 24) and batch["left_motion"].shape == (2, 1, 16, 24)
    assert set(batch["left_mes"].unique().tolist()) == {-1.0, 0.0, 1.0}
    assert 1 <= batch["disparity"].min() and batch["disparity"].max() < 31
    assert batch["valid"].dtype == torch.bool and 0.4 < batch["valid"].float().mean() < 0.6
    again = random_batch(2, 16, 24, num_channels=6, max_disparity=30.0, valid_fraction=0.5, seed=3)
    assert all(torch.equal(batch[k], again[k]) for k in batch)


def soft_argmax_in_the_volume_dtype(volume):
    probabilities = volume.softmax(dim=1)
    candidates = torch.arange(volume.shape[1], dtype=volume.dtype).view(1, -1, 1, 1)
    return (probabilities * candidates).sum(dim=1, keepdim=True)


def test_compiled_cpu_kernels_leave_the_training_step_unchanged(monkeypatch):
    """Outputs, loss, gradients and BatchNorm statistics of one float64 training step with the
    compiled kernels (deformable attention, correlation) equal those of the plain-PyTorch
    paths. (In float32 the two differ by rounding only, but this network amplifies rounding: scaling
    one input by 1 + 1e-7 already moves the gradient by 3e-3, relative L2.)"""
    monkeypatch.setattr(disparity, "soft_argmax", soft_argmax_in_the_volume_dtype)  # float32 otherwise
    torch.manual_seed(0)
    model = create_model("small").double().train()
    with torch.no_grad():  # offsets and weights off their initial values, so samples leave pixel centres
        model.mga.layers[0].attention.sampling_offsets.weight.normal_(0, 0.3)
        model.mga.layers[0].attention.attention_weights.weight.normal_(0, 0.3)
    reference_model = copy.deepcopy(model)
    batch = {k: v.double() if v.is_floating_point() else v for k, v in small_batch(2, 48, 72).items()}
    config = LossConfig()

    def step(network):
        outputs = network(batch)
        loss, _ = compute_loss(outputs, batch, config, model.config.max_disparity)
        loss.backward()
        return [loss, outputs["disparity"], outputs["eaa_left"], *outputs["pyramid"]]

    fast = step(model)
    with compiled.disabled():
        slow = step(reference_model)
    tolerance = dict(rtol=1e-9, atol=1e-9)
    for a, b in zip(fast, slow):
        torch.testing.assert_close(a, b, **tolerance)
    for (name, a), b in zip(model.named_buffers(), reference_model.buffers()):
        torch.testing.assert_close(a, b, **tolerance, msg=name)
    for (name, a), b in zip(model.named_parameters(), reference_model.parameters()):
        torch.testing.assert_close(a.grad, b.grad, **tolerance, msg=name)


@pytest.mark.parametrize("size", [(5, 7), (24, 48)], ids=["padded", "unpadded"])
def test_stack_padded_is_cat_then_pad_in_channels_last(size):
    from evstereo.models.evmgdispnet import stack_padded
    from evstereo.padding import apply_padding, padding_for

    left, right = torch.randn(2, 3, *size), torch.randn(2, 3, *size)
    padding = padding_for(*size, 24)
    stacked = stack_padded(left, right, padding)
    assert torch.equal(stacked, apply_padding(torch.cat((left, right)), padding))
    assert stacked.is_contiguous(memory_format=torch.channels_last)
