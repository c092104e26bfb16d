"""GPU memory of a training step, planned on the CPU: what autograd keeps, scaled to the config's crop.

A training step's memory is dominated by the tensors autograd saves for backward, and those grow
linearly with the pixels of a stereo pair (four times the pixels: 3.97x the bytes for the DSEC
model). :func:`probe_step` runs one training forward and loss of the config's model on the CPU at
two small sizes (:data:`PROBE_SIZES`), in float32 and under bfloat16 autocast, with and without
activation checkpointing of the MGA layers, and counts the unique storages saved for backward
(``torch.autograd.graph.saved_tensors_hooks``; parameters excluded, the inputs an MGA layer keeps
under checkpointing included). A line through the two sizes gives the bytes of one pair at any
size; :func:`plan_memory` scales it to the crop and the pairs per GPU and adds the float32
weights, their gradients, Adam's two moments, DDP's gradient buckets (with several GPUs) and,
under checkpointing, the one MGA layer recomputed at a time in backward. Everything is in GiB
(2^30 bytes).

What it leaves out goes into :data:`RESERVED_GIB`: the CUDA context, cuDNN workspaces, the
allocator's slack and backward's short-lived gradient buffers. ``benchmarks/gpu_check.py`` compares
the plan with ``torch.cuda.max_memory_allocated`` on a GPU.
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass

import torch

from evstereo.config import ConfigError
from evstereo.experiment.config import ExperimentConfig
from evstereo.losses import compute_loss
from evstereo.models import ModelConfig, create_model, random_batch
from evstereo.models.mga import DeformableEncoderLayer

GIB = float(2**30)
#: The two sizes (height, width) of the CPU measurement: multiples of the model's 24, small enough
#: for about a second per pass (the line through them predicts 96x96 within 1 %).
PROBE_SIZES = ((24, 48), (48, 48))
#: Memory of a card that training cannot use: CUDA context, cuDNN workspaces, allocator slack.
RESERVED_GIB = 2.0
PRECISIONS = ("fp32", "bf16")
#: The largest ``--gpu-memory`` taken (GB), a bound on a user's number.
MAX_GPU_MEMORY = 4096
#: Bytes per parameter outside autograd: float32 weight, gradient and Adam's two moments.
STATE_BYTES_PER_PARAMETER = 16
#: DDP's gradient buckets: one more float32 copy of the gradients.
DDP_BYTES_PER_PARAMETER = 4


class PlanError(ConfigError):
    """A plan that cannot be made: a GPU count or memory that is not positive, a batch that does not
    split over the GPUs, a config without a training crop."""


@dataclass(frozen=True)
class PixelLine:
    """Bytes of one stereo pair as ``fixed + per_pixel * height * width``."""

    fixed: float
    per_pixel: float

    @classmethod
    def through(cls, sizes: tuple[tuple[int, int], ...], values: list[float]) -> PixelLine:
        (h0, w0), (h1, w1) = sizes
        slope = (values[1] - values[0]) / (h1 * w1 - h0 * w0)
        return cls(max(0.0, values[0] - slope * h0 * w0), slope)

    def at(self, height: int, width: int) -> float:
        return self.fixed + self.per_pixel * height * width


@dataclass(frozen=True)
class StepProbe:
    """What :func:`probe_step` measured: per (precision, checkpoint_mga) the saved bytes of one pair,
    per precision the largest one MGA layer saves (recomputed at a time under checkpointing)."""

    saved: dict[tuple[str, bool], PixelLine]
    one_mga_layer: dict[str, PixelLine]
    parameters: int

    @property
    def can_checkpoint(self) -> bool:
        """Whether checkpointing the MGA layers was measured (it saves nothing with one layer)."""
        return any(checkpointed for _, checkpointed in self.saved)


@dataclass(frozen=True)
class MemoryEstimate:
    """Planned per-GPU memory in GiB of one setting."""

    precision: str
    pairs_per_gpu: int
    checkpoint_mga: bool
    activations: float
    model_state: float
    ddp_buckets: float
    recompute: float

    @property
    def total(self) -> float:
        return self.activations + self.model_state + self.ddp_buckets + self.recompute


@dataclass(frozen=True)
class MemoryPlan:
    """The config's setting at both precisions, and the changes that would make it fit."""

    height: int
    width: int
    batch_size: int
    gpus: int
    gpu_memory: float
    parameters: int
    current: dict[str, MemoryEstimate]
    suggestions: list[tuple[str, MemoryEstimate]]

    @property
    def usable(self) -> float:
        return self.gpu_memory - RESERVED_GIB

    def fits(self, estimate: MemoryEstimate) -> bool:
        return estimate.total <= self.usable


class _Saved:
    """What the pack hook hands autograd: the saved tensor, and the MGA layer (if any) it was saved in."""

    __slots__ = ("tensor", "layer", "__weakref__")

    def __init__(self, tensor: torch.Tensor, layer: int | None):
        self.tensor, self.layer = tensor, layer


def _count_saved(
    model: torch.nn.Module, batch: dict, config: ExperimentConfig, bf16: bool
) -> tuple[int, int]:
    """Bytes of the distinct storages one training forward + loss still keeps for backward at its
    end (a part of the graph that the loss does not reach is freed, and not counted), and the most
    that one MGA encoder layer saves inside itself."""
    parameters = {p.untyped_storage().data_ptr() for p in model.parameters()}
    saved: weakref.WeakSet[_Saved] = weakref.WeakSet()
    layer_inputs: list[torch.Tensor] = []  # kept alive by checkpointing, outside autograd's hooks
    current: list[int] = []

    def pack(tensor: torch.Tensor) -> _Saved:
        holder = _Saved(tensor, current[-1] if current else None)
        saved.add(holder)
        return holder

    def enter(module, args):
        layer_inputs.extend(arg for arg in args if torch.is_tensor(arg))
        current.append(len(current))

    hooks = [
        m.register_forward_pre_hook(enter) for m in model.modules() if isinstance(m, DeformableEncoderLayer)
    ]
    try:
        with torch.autograd.graph.saved_tensors_hooks(pack, lambda holder: holder.tensor):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                outputs = model(batch)
                loss, _ = compute_loss(outputs, batch, config.loss, config.model.max_disparity)
        del outputs
        storages: dict[int, int] = {}
        per_layer: dict[int, dict[int, int]] = {}
        for tensor, layer in [(h.tensor, h.layer) for h in saved] + [(t, None) for t in layer_inputs]:
            storage = tensor.untyped_storage()
            if storage.data_ptr() in parameters or not storage.nbytes():
                continue
            storages[storage.data_ptr()] = storage.nbytes()
            if layer is not None:
                per_layer.setdefault(layer, {})[storage.data_ptr()] = storage.nbytes()
        del loss
    finally:
        for hook in hooks:
            hook.remove()
    return sum(storages.values()), max((sum(v.values()) for v in per_layer.values()), default=0)


def probe_step(config: ExperimentConfig, sizes: tuple[tuple[int, int], ...] = PROBE_SIZES) -> StepProbe:
    """Measure on the CPU what one training step of ``config``'s model keeps for backward (see the
    module docstring); ``config`` is resolved (:func:`evstereo.experiment.config.resolve`)."""
    model_config: ModelConfig = config.model
    saved, one_layer = {}, {}
    parameters = 0
    checkpointing = (False, True) if model_config.use_mga and model_config.mga_layers > 1 else (False,)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        for checkpoint_mga in checkpointing:
            model = create_model(dataclasses.replace(model_config, checkpoint_mga=checkpoint_mga)).train()
            parameters = sum(p.numel() for p in model.parameters())
            for precision in PRECISIONS:
                counts = [
                    _count_saved(
                        model, random_batch(1, h, w, model_config.num_channels), config, precision == "bf16"
                    )
                    for h, w in sizes
                ]
                saved[(precision, checkpoint_mga)] = PixelLine.through(sizes, [c[0] for c in counts])
                if not checkpoint_mga:
                    one_layer[precision] = PixelLine.through(sizes, [c[1] for c in counts])
    return StepProbe(saved, one_layer, parameters)


def estimate(
    probe: StepProbe, height: int, width: int, pairs: int, gpus: int, precision: str, checkpoint_mga: bool
) -> MemoryEstimate:
    """Per-GPU GiB of training ``pairs`` stereo pairs of ``height x width`` per GPU on ``gpus`` GPUs."""
    checkpoint_mga = checkpoint_mga and probe.can_checkpoint
    return MemoryEstimate(
        precision=precision,
        pairs_per_gpu=pairs,
        checkpoint_mga=checkpoint_mga,
        activations=pairs * probe.saved[(precision, checkpoint_mga)].at(height, width) / GIB,
        model_state=probe.parameters * STATE_BYTES_PER_PARAMETER / GIB,
        ddp_buckets=probe.parameters * DDP_BYTES_PER_PARAMETER / GIB if gpus > 1 else 0.0,
        recompute=pairs * probe.one_mga_layer[precision].at(height, width) / GIB if checkpoint_mga else 0.0,
    )


def check_plan_inputs(config: ExperimentConfig, gpus: int, gpu_memory: float) -> tuple[int, int]:
    """The training crop (height, width); raises :class:`PlanError` naming the value that cannot be planned."""
    if isinstance(gpus, bool) or not isinstance(gpus, int) or gpus < 1:
        raise PlanError(f"--gpus must be a positive integer, got {gpus!r}")
    if not 0 < gpu_memory <= MAX_GPU_MEMORY:
        raise PlanError(
            f"--gpu-memory must be a positive number of GB up to {MAX_GPU_MEMORY}, got {gpu_memory!r}"
        )
    if config.train.batch_size % gpus:
        raise PlanError(f"train.batch_size={config.train.batch_size} does not split over {gpus} GPU(s)")
    if config.data.crop is None:
        raise PlanError(
            "data.crop is null (whole frames): give the training size, e.g. --set data.crop=[480,640]"
        )
    return tuple(config.data.crop)


def plan_memory(
    config: ExperimentConfig, gpus: int, gpu_memory: float, probe: StepProbe | None = None
) -> MemoryPlan:
    """Per-GPU memory of ``config`` (resolved) on ``gpus`` cards of ``gpu_memory`` GiB, and what would
    make it fit: fewer pairs per GPU with ``train.accumulate_steps``, ``model.checkpoint_mga``, more GPUs.

    Raises:
        PlanError: naming the value (see :func:`check_plan_inputs`).
    """
    height, width = check_plan_inputs(config, gpus, gpu_memory)
    probe = probe or probe_step(config)
    batch = config.train.batch_size
    if batch % (gpus * config.train.accumulate_steps):
        raise PlanError(
            f"train.batch_size={batch} does not split over {gpus} GPU(s) x train.accumulate_steps="
            f"{config.train.accumulate_steps} passes"
        )
    pairs = batch // gpus // config.train.accumulate_steps
    checkpointed = config.model.checkpoint_mga
    current = {p: estimate(probe, height, width, pairs, gpus, p, checkpointed) for p in PRECISIONS}
    usable = gpu_memory - RESERVED_GIB
    suggestions: list[tuple[str, MemoryEstimate]] = []
    for precision in PRECISIONS:
        if current[precision].total <= usable:
            continue
        per_gpu = batch // gpus
        for checkpoint in dict.fromkeys((checkpointed, True)) if probe.can_checkpoint else (checkpointed,):
            for k in sorted((k for k in range(1, per_gpu + 1) if per_gpu % k == 0), reverse=True):
                option = estimate(probe, height, width, k, gpus, precision, checkpoint)
                if option.total <= usable:
                    changes = [f"train.accumulate_steps={per_gpu // k}"] if k != per_gpu else []
                    if checkpoint and not checkpointed:
                        changes.append("model.checkpoint_mga=true")
                    suggestions.append((" ".join(changes), option))
                    break
        more = next(
            (
                g
                for g in range(gpus + 1, batch + 1)
                if batch % g == 0
                and estimate(probe, height, width, batch // g, g, precision, checkpointed).total <= usable
            ),
            None,
        )
        if more is not None:
            suggestions.append(
                (f"{more} GPUs", estimate(probe, height, width, batch // more, more, precision, checkpointed))
            )
    return MemoryPlan(height, width, batch, gpus, gpu_memory, probe.parameters, current, suggestions)


def format_plan(plan: MemoryPlan, name: str) -> str:
    """The plan as a table, every figure in GiB."""
    current = plan.current
    pairs = current["fp32"].pairs_per_gpu
    lines = [
        f"{name}: batch {plan.batch_size} on {plan.gpus} GPU(s) of {plan.gpu_memory:g} GiB = {pairs} pair(s) "
        f"per GPU per step at {plan.height}x{plan.width}; {plan.parameters / 1e6:.2f} M parameters"
        + ("; model.checkpoint_mga on" if current["fp32"].checkpoint_mga else ""),
        f"{'per GPU (GiB)':<34}{'fp32':>9}{'bf16':>9}",
    ]
    rows = [
        ("saved for backward", "activations"),
        ("weights, gradients, Adam", "model_state"),
        ("DDP gradient buckets", "ddp_buckets"),
        ("one MGA layer recomputed", "recompute"),
    ]
    for label, attribute in rows:
        lines.append(f"{label:<34}" + "".join(f"{getattr(current[p], attribute):>9.2f}" for p in PRECISIONS))
    lines.append(f"{'total':<34}" + "".join(f"{current[p].total:>9.2f}" for p in PRECISIONS))
    usable = f"fits (<= {plan.usable:g} GiB: {RESERVED_GIB:g} reserved)"
    lines.append(
        f"{usable:<34}" + "".join(f"{'yes' if plan.fits(current[p]) else 'no':>9}" for p in PRECISIONS)
    )
    if plan.suggestions:
        lines.append("would fit:")
        for change, option in plan.suggestions:
            lines.append(
                f"  {option.precision}: {change or 'as it is'} ({option.pairs_per_gpu} pair(s) per GPU per pass): "
                f"{option.total:.2f} GiB"
            )
    elif not any(plan.fits(current[p]) for p in PRECISIONS):
        lines.append("nothing planned fits: a smaller data.crop or larger GPUs")
    return "\n".join(lines)


def memory_warning(plan: MemoryPlan, precision: str) -> str | None:
    """The warning a training run on a GPU gives before its first step when ``plan`` says it will not
    fit (``precision``: ``fp32`` or ``bf16``, for float16 too); ``None`` when it fits."""
    current = plan.current[precision]
    if plan.fits(current):
        return None
    remedies = [change or "as it is" for change, option in plan.suggestions if option.precision == precision]
    remedy = f"; it would fit with {remedies[0]}" if remedies else ""
    return (
        f"evstereo plan: this run needs about {current.total:.1f} GiB per GPU ({precision}, "
        f"{current.pairs_per_gpu} pair(s) of {plan.height}x{plan.width} per pass), more than the "
        f"{plan.usable:.1f} GiB usable of this {plan.gpu_memory:.1f} GiB GPU: it may run out of memory "
        f"at the first step{remedy} (evstereo plan CONFIG --gpus {plan.gpus} --gpu-memory {plan.gpu_memory:.0f})"
    )
