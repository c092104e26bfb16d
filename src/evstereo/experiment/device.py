"""Where and in what precision the package runs: the device by name, autocast, batches to the device."""

from __future__ import annotations

import contextlib
import functools
import os
import warnings
from dataclasses import dataclass

import torch

from evstereo.config import quoted
from evstereo.errors import EvstereoError
from evstereo.limits import MAX_WORKERS


class DeviceError(EvstereoError, ValueError):
    """A device name that is unknown, or names a device this machine or this torch build lacks."""


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``"auto"`` (CUDA when available, else CPU), ``"cpu"``, ``"cuda"`` or ``"cuda:N"``.

    Raises:
        DeviceError: naming the device: not one of those, CUDA asked for but not available, or a
            GPU index this machine does not have.
    """
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError, ValueError):
        raise DeviceError(f"unknown device {quoted(name)}: expected auto, cpu, cuda or cuda:N") from None
    if device.type not in ("cpu", "cuda"):
        raise DeviceError(f"device {quoted(name)}: evstereo runs on auto, cpu, cuda or cuda:N")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            why = (
                "this torch build has no CUDA support" if torch.version.cuda is None else "no GPU is visible"
            )
            raise DeviceError(f"device {quoted(name)} asked for, but CUDA is not available ({why})")
        if device.index is None:
            device = torch.device("cuda", local_rank)
        if device.index >= torch.cuda.device_count():
            raise DeviceError(
                f"device {quoted(name)}: this machine has {torch.cuda.device_count()} CUDA device(s)"
            )
    return device


def to_device(batch: dict, device: torch.device) -> dict:
    """The batch with its tensors on ``device`` (strings and numbers left as they are)."""
    non_blocking = device.type == "cuda"
    return {k: v.to(device, non_blocking=non_blocking) if torch.is_tensor(v) else v for k, v in batch.items()}


#: The first CUDA compute capability with native bfloat16 (Ampere, 8.0). Before it (V100 7.0,
#: T4 7.5) ``torch.cuda.is_bf16_supported()`` still says yes, but bfloat16 is emulated and slow.
NATIVE_BF16_CAPABILITY = (8, 0)
PRECISION_NAMES = {torch.bfloat16: "bf16", torch.float16: "fp16", None: "off"}


def amp_dtype(
    device: torch.device, amp: str, capability: tuple[int, int] | None = None
) -> torch.dtype | None:
    """The autocast dtype of ``amp`` (``auto``/``bf16``/``fp16``/``off``) on ``device``; ``None``: none.

    CUDA: ``auto`` is bfloat16 on GPUs of compute capability 8.0 and later, float16 before
    (``capability``: the GPU's, read from the device when not given). CPU: bfloat16 only when
    ``bf16`` is asked for. Elsewhere none.

    >>> amp_dtype(torch.device("cuda"), "auto", (7, 0)), amp_dtype(torch.device("cuda"), "auto", (8, 6))
    (torch.float16, torch.bfloat16)
    """
    if amp == "off":
        return None
    if device.type == "cpu":
        return torch.bfloat16 if amp == "bf16" else None
    if device.type != "cuda":
        return None
    if amp == "fp16":
        return torch.float16
    if amp == "bf16":
        return torch.bfloat16
    if capability is None:
        capability = torch.cuda.get_device_capability(device)
    return torch.bfloat16 if tuple(capability) >= NATIVE_BF16_CAPABILITY else torch.float16


def needs_loss_scaling(dtype: torch.dtype | None) -> bool:
    """Whether training under autocast to ``dtype`` needs a GradScaler: float16 only (its range
    underflows small gradients; bfloat16 has float32's)."""
    return dtype == torch.float16


def autocast(device: torch.device, amp: str):
    """The autocast context for ``amp`` (``auto``/``bf16``/``fp16``/``off``), dtype as :func:`amp_dtype`.

    CPU autocast pays only on CPUs with native bfloat16 (AVX512-BF16, AMX); a warning says so elsewhere.
    """
    dtype = amp_dtype(device, amp)
    if dtype is None:
        return contextlib.nullcontext()
    if device.type == "cpu" and cpu_bf16_support() is False:
        warnings.warn(
            "bfloat16 autocast (train.amp, --precision) on a CPU without native bfloat16 (no avx512_bf16 / amx_bf16): "
            "autocast is emulated and slower than float32",
            stacklevel=2,
        )
    return torch.autocast(device.type, dtype=dtype)


@functools.cache
def cpu_bf16_support() -> bool | None:
    """Whether this CPU computes bfloat16 natively (``avx512_bf16`` or ``amx_bf16`` in /proc/cpuinfo);
    None where that cannot be read."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return bool(flags & {"avx512_bf16", "amx_bf16"})
    except OSError:
        pass
    return None


#: ``--precision`` of the commands that run a model over a data set, and the autocast each means.
INFERENCE_PRECISIONS = {"fp32": "off", "bf16": "bf16", "fp16": "fp16"}


def default_workers(device: torch.device) -> int:
    """DataLoader workers when none are given: on a GPU enough to keep it fed (4, fewer on small
    machines), on the CPU none (the workers would take the network's cores)."""
    if device.type != "cuda":
        return 0
    return max(1, min(4, (os.cpu_count() or 2) - 1))


@dataclass(frozen=True)
class RunOptions:
    """Where and how a command runs a model over a data set (``evaluate``, ``submit``).

    Attributes:
        device: ``auto`` (CUDA when available), ``cpu``, ``cuda`` or ``cuda:N``.
        precision: ``fp32``, ``bf16`` or ``fp16`` (autocast; ``fp16`` on CUDA only).
        workers: DataLoader workers; ``None``: :func:`default_workers` of the device.
        batch_size: frames per forward pass.
    """

    device: str = "auto"
    precision: str = "fp32"
    workers: int | None = None
    batch_size: int = 1

    def resolve(self) -> tuple[torch.device, str, int]:
        """The device, the autocast setting (``off``/``bf16``/``fp16``) and the workers.

        Raises:
            DeviceError: an unknown device or precision, fp16 on the CPU, workers or batch size out of range.
        """
        if self.precision not in INFERENCE_PRECISIONS:
            raise DeviceError(
                f"--precision must be one of {', '.join(INFERENCE_PRECISIONS)}, got {self.precision!r}"
            )
        if self.workers is not None and self.workers < 0:
            raise DeviceError(f"--workers must be >= 0, got {self.workers}")
        if self.workers is not None and self.workers > MAX_WORKERS:
            raise DeviceError(f"--workers must be <= {MAX_WORKERS}, got {self.workers}")
        if self.batch_size < 1:
            raise DeviceError(f"--batch-size must be >= 1, got {self.batch_size}")
        device = resolve_device(self.device)
        if self.precision == "fp16" and device.type != "cuda":
            raise DeviceError(f"--precision fp16 runs on CUDA only, not on {device}: use bf16 or fp32")
        workers = default_workers(device) if self.workers is None else self.workers
        return device, INFERENCE_PRECISIONS[self.precision], workers


DEFAULT_RUN = RunOptions()
