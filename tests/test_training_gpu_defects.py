"""GPU and multi-process defects, each tested on the CPU: autocast by the GPU's capability, loss
scaling, per-rank RNG states with fewer devices, gradient accumulation, DDP options, the plan's warning."""

from __future__ import annotations

import contextlib
import os

import pytest
import torch
import torch.distributed as dist

from evstereo.experiment.checkpoint import (
    CheckpointError,
    cuda_state_for,
    restore_rng_states,
    rng_states,
    states_of_rank,
)
from evstereo.experiment.device import amp_dtype, needs_loss_scaling
from evstereo.losses import LossConfig, compute_loss
from evstereo.models import create_model, random_batch
from evstereo.training.distributed import DistInfo
from evstereo.training.memory_plan import MemoryPlan, estimate, memory_warning
from evstereo.training.trainer import accumulate_gradients, split_batch, use_cudnn_benchmark, wrap_ddp

CUDA = torch.device("cuda", 0)
CPU = torch.device("cpu")


@pytest.mark.parametrize(
    ("capability", "expected"),
    [
        ((6, 1), torch.float16),
        ((7, 0), torch.float16),
        ((7, 5), torch.float16),
        ((8, 0), torch.bfloat16),
        ((9, 0), torch.bfloat16),
    ],
)
def test_auto_precision_is_bf16_only_where_the_gpu_computes_it_natively(capability, expected):
    assert amp_dtype(CUDA, "auto", capability) == expected
    assert needs_loss_scaling(amp_dtype(CUDA, "auto", capability)) == (expected == torch.float16)


def test_explicit_precisions_and_the_cpu():
    assert (
        amp_dtype(CUDA, "bf16", (7, 0)) == torch.bfloat16 and amp_dtype(CUDA, "fp16", (9, 0)) == torch.float16
    )
    assert amp_dtype(CUDA, "off", (9, 0)) is None
    assert [amp_dtype(CPU, amp) for amp in ("auto", "fp16", "off")] == [None, None, None]
    assert amp_dtype(CPU, "bf16") == torch.bfloat16 and not needs_loss_scaling(torch.bfloat16)


def test_cudnn_benchmark_only_on_cuda_with_a_fixed_crop():
    assert use_cudnn_benchmark(CUDA, (432, 576))
    assert not use_cudnn_benchmark(CUDA, None) and not use_cudnn_benchmark(CPU, (432, 576))


# -- RNG states ---------------------------------------------------------------------------------------
def test_cuda_states_of_more_devices_than_visible_are_tolerated_with_a_warning():
    four = [torch.full((16,), i, dtype=torch.uint8) for i in range(4)]
    state, warning = cuda_state_for(four, 1, 2)
    assert torch.equal(state, four[1]) and warning is None
    state, warning = cuda_state_for(four[:1], 1, 2)  # saved with one device, this process on device 1
    assert state is None and "of 1 device(s), this process runs on device 1" in warning
    state, warning = cuda_state_for(four[0], 3, 4)  # one device's state (this version's format)
    assert torch.equal(state, four[0]) and warning is None
    assert cuda_state_for(four, 0, 0) == (None, cuda_state_for(four, 0, 0)[1])
    assert "no CUDA device is visible" in cuda_state_for(four, 0, 0)[1]


def test_each_rank_restores_its_own_states_and_a_changed_count_warns():
    per_rank = [{"rank": 0}, {"rank": 1}, {"rank": 2}]
    assert states_of_rank(per_rank, 1, 3) == ({"rank": 1}, None)
    state, warning = states_of_rank(per_rank, 1, 2)
    assert state == {"rank": 1} and "saved by 3 process(es) and the run resumes with 2" in warning
    assert states_of_rank(per_rank, 4, 5)[0] == {"rank": 2}
    assert states_of_rank({"rank": 0}, 0, 1) == ({"rank": 0}, None)  # one process's, as a dict


def test_a_checkpoint_of_four_gpus_resumes_on_this_machine_with_a_warning(tmp_path):
    saved = rng_states()
    saved["cuda"] = [torch.zeros(16, dtype=torch.uint8)] * 4  # what get_rng_state_all() saved on 4 GPUs
    expected = torch.rand(3)
    torch.rand(5)
    with pytest.warns(UserWarning, match="CUDA RNG state"):
        restore_rng_states([saved], tmp_path / "last.pt")
    assert torch.equal(torch.rand(3), expected)
    with pytest.raises(CheckpointError, match="last.pt: the saved RNG states are damaged"):
        restore_rng_states([], tmp_path / "last.pt")


# -- gradient accumulation ----------------------------------------------------------------------------
def frozen_batchnorm_model():
    """The small model with its batch normalisation in eval mode (running statistics): the only
    layers whose output depends on how a batch is split."""
    torch.manual_seed(0)
    model = create_model("small").train()
    for module in model.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.eval()
    return model


@pytest.mark.parametrize("passes", [2, 4])
def test_accumulating_k_passes_of_b_is_one_step_of_k_times_b(passes):
    """Exact where every pass has as many supervised pixels: all ground truth valid, and no census
    loss (a mean over the pixels its warp keeps, which differ per sample; with it the passes' pixels
    weigh differently, by 0.8 % of the EAA's gradients here)."""
    batch = random_batch(4, 48, 48, seed=7)
    gradients = []
    for split in (1, passes):
        model = frozen_batchnorm_model()

        def loss_of(part, model=model):
            return compute_loss(model(part), part, LossConfig(census_weight=0.0), model.config.max_disparity)

        loss, parts = accumulate_gradients(
            split_batch(batch, split), loss_of, torch.Tensor.backward, contextlib.nullcontext
        )
        gradients.append(
            (loss, parts, {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None})
        )
    (loss_1, parts_1, grads_1), (loss_k, parts_k, grads_k) = gradients
    assert grads_1.keys() == grads_k.keys() and len(grads_1) > 50
    torch.testing.assert_close(loss_k, loss_1, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(parts_k["disparity"], parts_1["disparity"], rtol=1e-5, atol=1e-6)
    for name, grad in grads_1.items():  # float32 sums in another order: relative to the tensor's norm
        assert (grads_k[name] - grad).norm() <= 1e-4 * grad.norm() + 1e-9, name


def test_split_batch_cuts_tensors_and_lists_and_refuses_an_uneven_split():
    batch = {"x": torch.arange(6).view(6, 1), "sequence": list("abcdef"), "scale": 2.0}
    parts = split_batch(batch, 3)
    assert [p["sequence"] for p in parts] == [["a", "b"], ["c", "d"], ["e", "f"]]
    assert torch.equal(parts[2]["x"], torch.tensor([[4], [5]])) and parts[1]["scale"] == 2.0
    with pytest.raises(ValueError, match="a batch of 6 does not split into 4 passes"):
        split_batch(batch, 4)


# -- DDP options --------------------------------------------------------------------------------------
def test_ddp_does_not_broadcast_buffers_under_synced_batchnorm(tmp_path):
    store = dist.FileStore(os.fspath(tmp_path / "store"), 1)
    dist.init_process_group("gloo", store=store, rank=0, world_size=1)
    try:
        info = DistInfo(0, 2, 0, CPU)  # as one process of two sees it
        model = torch.nn.Sequential(torch.nn.Conv2d(1, 2, 1), torch.nn.BatchNorm2d(2))
        assert wrap_ddp(model, info, synced_batchnorm=True).broadcast_buffers is False
        assert wrap_ddp(model, info, synced_batchnorm=False).broadcast_buffers is True
        assert wrap_ddp(model, DistInfo(0, 1, 0, CPU), synced_batchnorm=True) is model
    finally:
        dist.destroy_process_group()


# -- the plan's warning -------------------------------------------------------------------------------
def test_the_training_warning_gives_the_planned_figure_and_a_remedy():
    from evstereo.training.memory_plan import PixelLine, StepProbe

    gib = 2.0**30
    line = PixelLine(0.0, 4 * gib / (432 * 576))  # 4 GiB per pair at 432x576
    probe = StepProbe({("fp32", False): line, ("bf16", False): line}, {"fp32": line, "bf16": line}, 1000)
    current = {p: estimate(probe, 432, 576, 4, 4, p, False) for p in ("fp32", "bf16")}
    fitting = estimate(probe, 432, 576, 2, 4, "fp32", False)
    plan = MemoryPlan(432, 576, 16, 4, 12.0, 1000, current, [("train.accumulate_steps=2", fitting)])
    message = memory_warning(plan, "fp32")
    assert "needs about 16.0 GiB per GPU (fp32, 4 pair(s) of 432x576 per pass)" in message
    assert "10.0 GiB usable of this 12.0 GiB GPU" in message and "train.accumulate_steps=2" in message
    roomy = MemoryPlan(432, 576, 16, 4, 40.0, 1000, current, [])
    assert memory_warning(roomy, "fp32") is None and memory_warning(roomy, "bf16") is None
    # Positive control: at bf16 the same 12 GiB GPU gets the warning, naming bf16 (there is no
    # bf16 remedy in the plan, so none is offered).
    bf16 = memory_warning(plan, "bf16")
    assert bf16 is not None and "(bf16, 4 pair(s)" in bf16 and "it would fit with" not in bf16


# -- no per-step collective for a budget that is not set ----------------------------------------------
def test_without_a_time_budget_a_step_has_one_collective_check_the_divergence_one(
    tiny_tree, tmp_path, monkeypatch
):
    from conftest import REPO_ROOT
    from evstereo.experiment.config import load_experiment
    from evstereo.training import trainer

    calls = []
    original = trainer.any_true

    def counting(flag, info):
        calls.append(flag)
        return original(flag, info)

    monkeypatch.setattr(trainer, "any_true", counting)
    overrides = [f"data.root={tiny_tree}", "train.max_steps=3", "data.val_split="]
    config = load_experiment(REPO_ROOT / "configs" / "tiny.yaml", overrides)
    assert trainer.train(config, tmp_path / "run").steps == 3
    assert len(calls) == 3  # the loss check of each step; no budget check
