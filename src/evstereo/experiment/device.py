"""Where and in what precision the package runs: the device by name, autocast, batches to the device."""

from __future__ import annotations

import contextlib
import functools
import warnings

import torch

from evstereo.errors import EvstereoError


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
        raise DeviceError(f"unknown device {name!r}: expected auto, cpu, cuda or cuda:N") from None
    if device.type not in ("cpu", "cuda"):
        raise DeviceError(f"device {name!r}: evstereo runs on auto, cpu, cuda or cuda:N")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            why = (
                "this torch build has no CUDA support" if torch.version.cuda is None else "no GPU is visible"
            )
            raise DeviceError(f"device {name!r} asked for, but CUDA is not available ({why})")
        if device.index is None:
            device = torch.device("cuda", local_rank)
        if device.index >= torch.cuda.device_count():
            raise DeviceError(f"device {name!r}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    return device


def to_device(batch: dict, device: torch.device) -> dict:
    """The batch with its tensors on ``device`` (strings and numbers left as they are)."""
    non_blocking = device.type == "cuda"
    return {k: v.to(device, non_blocking=non_blocking) if torch.is_tensor(v) else v for k, v in batch.items()}


def autocast(device: torch.device, amp: str):
    """The autocast context for ``amp`` (``auto``/``bf16``/``fp16``/``off``).

    CUDA: ``auto`` is bfloat16 where supported, else float16. CPU: only an explicit ``bf16``
    turns autocast on (``auto`` and ``fp16`` are no-ops there, so CPU runs stay float32 unless asked);
    it pays only on CPUs with native bfloat16 (AVX512-BF16, AMX), and a warning says so elsewhere.
    """
    if amp == "off":
        return contextlib.nullcontext()
    if device.type == "cpu":
        if amp != "bf16":
            return contextlib.nullcontext()
        if cpu_bf16_support() is False:
            warnings.warn(
                "bfloat16 autocast (train.amp, --precision) on a CPU without native bfloat16 (no avx512_bf16 / amx_bf16): "
                "autocast is emulated and slower than float32",
                stacklevel=2,
            )
        return torch.autocast("cpu", dtype=torch.bfloat16)
    if device.type != "cuda":
        return contextlib.nullcontext()
    if amp == "fp16":
        dtype = torch.float16
    elif amp == "bf16" or torch.cuda.is_bf16_supported():
        dtype = torch.bfloat16
    else:
        dtype = torch.float16
    return torch.autocast("cuda", dtype=dtype)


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
