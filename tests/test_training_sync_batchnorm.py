"""SyncBatchNorm under DDP: two real gloo processes normalise as one process over the whole batch."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
import torch.nn as nn
from torch.nn.parallel import DistributedDataParallel

from evstereo.training.sync_batchnorm import ProcessGroupBatchNorm2d, convert_sync_batchnorm

WORLD_SIZE = 2
BATCH = (3, 5)  # samples of each process: unequal shares


def small_network() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(
        nn.Conv2d(2, 4, 3, padding=1),
        nn.BatchNorm2d(4),
        nn.ReLU(),
        nn.Conv2d(4, 3, 3, padding=1),
        nn.BatchNorm2d(3, affine=False),
    )


def whole_batch() -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(1)
    x = torch.randn(sum(BATCH), 2, 6, 7, generator=generator) * 3 + 5  # far from zero mean
    weights = torch.randn(sum(BATCH), 3, 6, 7, generator=generator)
    return x, weights


def bn_state(model: nn.Module) -> dict:
    return {k: v.clone() for k, v in model.state_dict().items() if "running" in k or "num_batches" in k}


def one_step(model: nn.Module, x: torch.Tensor, weights: torch.Tensor, scale: float) -> tuple:
    x = x.clone().requires_grad_(True)
    out = model(x)
    ((out * weights).sum() * scale).backward()
    module = model.module if isinstance(model, DistributedDataParallel) else model
    grads = {name: p.grad.clone() for name, p in module.named_parameters()}
    return out.detach(), x.grad, grads


def worker(rank: int, init_file: str, results: dict) -> None:
    dist.init_process_group("gloo", init_method=f"file://{init_file}", rank=rank, world_size=WORLD_SIZE)
    try:
        model = convert_sync_batchnorm(small_network())
        ddp = DistributedDataParallel(model)
        x, weights = whole_batch()
        start = sum(BATCH[:rank])
        part = slice(start, start + BATCH[rank])
        # DDP averages gradients over the processes: scale so that their mean is the whole batch's.
        out, x_grad, grads = one_step(ddp, x[part], weights[part], WORLD_SIZE / sum(BATCH))
        results[rank] = (out, x_grad, grads, bn_state(model))
    finally:
        dist.destroy_process_group()


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory):
    manager = mp.Manager()
    results = manager.dict()
    init_file = str(tmp_path_factory.mktemp("gloo") / "init")
    mp.spawn(worker, args=(init_file, results), nprocs=WORLD_SIZE, join=True)
    return dict(results)


@pytest.mark.slow
def test_two_processes_normalise_as_one_process_with_the_whole_batch(two_processes):
    model = small_network()
    x, weights = whole_batch()
    out, x_grad, grads = one_step(model, x, weights, 1.0 / sum(BATCH))
    expected_state = bn_state(model)
    outputs = torch.cat([two_processes[rank][0] for rank in range(WORLD_SIZE)])
    input_grads = torch.cat([two_processes[rank][1] for rank in range(WORLD_SIZE)])
    torch.testing.assert_close(outputs, out, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(input_grads / WORLD_SIZE, x_grad, rtol=1e-4, atol=1e-7)  # see worker()
    for rank in range(WORLD_SIZE):
        _, _, rank_grads, state = two_processes[rank]
        for name, value in expected_state.items():
            torch.testing.assert_close(state[name], value, rtol=1e-5, atol=1e-6, msg=f"rank {rank}: {name}")
        for name, grad in grads.items():
            torch.testing.assert_close(
                rank_grads[name], grad, rtol=1e-4, atol=2e-5, msg=f"rank {rank}: {name}"
            )


def test_plain_batchnorm_over_half_the_batch_differs(two_processes):
    """What the synchronisation fixes: one process's share has other statistics than the whole batch."""
    model = small_network()
    x, weights = whole_batch()
    one_step(model, x[: BATCH[0]], weights[: BATCH[0]], 1.0)
    half = bn_state(model)["1.running_mean"]
    assert not torch.allclose(half, two_processes[0][3]["1.running_mean"], atol=1e-3)


def test_conversion_keeps_parameters_buffers_and_state_dict():
    model = small_network()
    model[1].running_mean.fill_(0.5)
    before = copy.deepcopy(model.state_dict())
    converted = convert_sync_batchnorm(model)
    assert isinstance(converted[1], ProcessGroupBatchNorm2d) and isinstance(
        converted[4], ProcessGroupBatchNorm2d
    )
    assert converted[4].weight is None and not converted[4].affine
    after = converted.state_dict()
    assert after.keys() == before.keys() and all(torch.equal(after[k], before[k]) for k in before)
    # Without a process group it is plain batch normalisation.
    x, weights = whole_batch()
    reference = small_network()
    reference[1].running_mean.fill_(0.5)
    torch.testing.assert_close(converted(x), reference(x))
