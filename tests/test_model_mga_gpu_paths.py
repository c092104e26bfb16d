"""MGA on a GPU: activation checkpointing gives the same gradients, the forward copies nothing from
the host, and the deformable attention's chunk size follows the device."""

from __future__ import annotations

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from evstereo.models.mga import MotionGuidedAttention
from evstereo.models.ops.ms_deform_attn import (
    DEFAULT_QUERIES_PER_CHUNK,
    ms_deform_attn,
    queries_per_chunk_for,
)


class HostTensors(TorchDispatchMode):
    """Counts the tensors made from Python data (``torch.tensor(...)``: on a GPU, a host copy that waits)."""

    def __init__(self):
        super().__init__()
        self.count = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        if func is torch.ops.aten.lift_fresh.default:
            self.count += 1
        return func(*args, **(kwargs or {}))


def mga_and_inputs(checkpoint_layers: bool, dropout: float = 0.0):
    torch.manual_seed(0)
    mga = MotionGuidedAttention(16, 3, 4, 2, 32, dropout, checkpoint_layers=checkpoint_layers).train()
    with torch.no_grad():
        for layer in mga.layers:
            layer.attention.sampling_offsets.weight.normal_(0, 0.5)
            layer.attention.attention_weights.weight.normal_(0, 0.5)
    gen = torch.Generator().manual_seed(1)
    features = [
        torch.randn(2, 16, h, w, generator=gen, requires_grad=True) for h, w in ((8, 12), (4, 6), (2, 3))
    ]
    motion = torch.rand(2, 1, 24, 36, generator=gen)
    return mga, features, motion


def gradients(checkpoint_layers: bool, dropout: float) -> tuple[list[torch.Tensor], dict[str, torch.Tensor]]:
    mga, features, motion = mga_and_inputs(checkpoint_layers, dropout)
    torch.manual_seed(5)  # the same dropout masks in both runs
    outputs = mga(features, motion)
    sum(((o * (i + 1)) ** 2).sum() for i, o in enumerate(outputs)).backward()
    return [f.grad for f in features], {n: p.grad for n, p in mga.named_parameters()}


def test_checkpointed_mga_layers_give_the_same_gradients_dropout_included():
    for dropout in (0.0, 0.3):
        plain_inputs, plain = gradients(False, dropout)
        checked_inputs, checked = gradients(True, dropout)
        assert plain.keys() == checked.keys() and all(g is not None for g in plain.values())
        for name, grad in plain.items():
            torch.testing.assert_close(checked[name], grad, rtol=1e-5, atol=1e-6, msg=name)
        for a, b in zip(checked_inputs, plain_inputs):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_checkpointed_mga_keeps_less_for_backward():
    def saved_bytes(checkpoint_layers: bool) -> int:
        mga, features, motion = mga_and_inputs(checkpoint_layers)
        storages = {}

        def pack(t):
            storages[t.untyped_storage().data_ptr()] = t.untyped_storage().nbytes()
            return t

        with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
            mga(features, motion)
        return sum(storages.values())

    assert saved_bytes(True) < 0.5 * saved_bytes(False)


def test_mga_forward_makes_no_tensor_from_host_data_after_the_first_call_at_a_size():
    mga, features, motion = mga_and_inputs(False)
    mga(features, motion)  # builds the constants of these sizes once
    with HostTensors() as counter:
        mga(features, motion)
    assert counter.count == 0


def test_pytorch_deformable_attention_makes_no_tensor_from_host_data_after_the_first_call():
    gen = torch.Generator().manual_seed(0)
    shapes = [(5, 7), (3, 4)]
    value = torch.randn(2, 47, 2, 4, generator=gen)
    locations = torch.rand(2, 9, 2, 2, 3, 2, generator=gen)
    weights = torch.rand(2, 9, 2, 2, 3, generator=gen)
    ms_deform_attn(value, shapes, locations, weights, implementation="pytorch")
    with HostTensors() as counter:
        ms_deform_attn(value, shapes, locations, weights, implementation="pytorch")
    assert counter.count == 0


def test_queries_per_chunk_is_cache_sized_on_the_cpu_and_large_on_a_gpu():
    assert queries_per_chunk_for(torch.device("cpu"), 8, 6, 4) == DEFAULT_QUERIES_PER_CHUNK
    gpu = queries_per_chunk_for(torch.device("cuda", 0), 8, 6, 4)
    assert gpu >= 5 * DEFAULT_QUERIES_PER_CHUNK
    assert queries_per_chunk_for(torch.device("cuda"), 64, 64, 64) == DEFAULT_QUERIES_PER_CHUNK
