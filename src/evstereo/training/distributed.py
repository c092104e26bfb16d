"""Distributed data parallel through ``torchrun``: process group set-up and small collective helpers.

``torchrun`` sets ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK``; without them everything runs in one
process. The backend is NCCL when the device is CUDA, gloo otherwise (CPU DDP, used by the tests).

Under ``torchrun`` a refusal is said once, by the main process (rank 0): an error that rank 0 also
says is marked (:func:`said_by_main`) and the command line of another rank exits without a word.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass

import torch
import torch.distributed as dist

from evstereo.errors import EvstereoError
from evstereo.experiment.device import resolve_device


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands: ``rank`` of ``world_size`` processes, on ``device``.

    ``owns_process_group``: the process group was created by :func:`init_distributed` (and is
    destroyed by :func:`shutdown_distributed`), not by the caller.
    """

    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    owns_process_group: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def init_distributed(device_name: str = "auto") -> DistInfo:
    """Join the ``torchrun`` process group if there is one; returns this process's :class:`DistInfo`."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = resolve_device(device_name, local_rank)
    owns = world_size > 1 and not dist.is_initialized()
    if owns:
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", rank=rank, world_size=world_size)
    return DistInfo(rank, world_size, local_rank, device, owns)


def shutdown_distributed(info: DistInfo) -> None:
    """Leave the process group that :func:`init_distributed` created (one made by the caller stays)."""
    if info.owns_process_group and dist.is_initialized():
        dist.destroy_process_group()


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()


def any_true(flag: bool, info: DistInfo) -> bool:
    """True on every rank when ``flag`` is true on at least one rank."""
    if not info.enabled:
        return flag
    value = torch.tensor([1.0 if flag else 0.0], device=info.device)
    dist.all_reduce(value, op=dist.ReduceOp.MAX)
    return bool(value.item() > 0)


#: The attribute that marks an error the main process says too (see :func:`said_by_main`).
_SAID_BY_MAIN = "_evstereo_said_by_main"


class PeerFailed(EvstereoError, RuntimeError):
    """Another process of the run failed; the message is that process's error."""


def launched_rank() -> tuple[int, int]:
    """``(rank, world size)`` of this process as ``torchrun`` set them; ``(0, 1)`` outside one."""
    return int(os.environ.get("RANK", "0")), int(os.environ.get("WORLD_SIZE", "1"))


def said_by_main(error: BaseException) -> bool:
    """True on a process other than the main one when the main process reports ``error`` too:
    ``error``, or an error it was raised from (``raise ... from``), is marked as shared with it."""
    rank, world_size = launched_rank()
    if world_size <= 1 or rank == 0:
        return False
    seen: BaseException | None = error
    while seen is not None:
        if getattr(seen, _SAID_BY_MAIN, False):
            return True
        seen = seen.__cause__
    return False


@contextlib.contextmanager
def same_on_every_rank():
    """Checks of the command line and the config before the process group exists: every process
    makes them alike on the same arguments and files, so a refusal there is said by the main one.
    Processes on another node than the main one (``GROUP_RANK`` not 0) may see other files: their
    refusals stay their own."""
    try:
        yield
    except Exception as exc:
        if os.environ.get("GROUP_RANK", "0") == "0":
            setattr(exc, _SAID_BY_MAIN, True)
        raise


def share_failure(error: BaseException | None, info: DistInfo) -> None:
    """Collective (every rank calls it): raise ``error`` on its rank and :class:`PeerFailed`, with
    the first failed rank's message, on every other rank, when any rank had an error."""
    if not info.enabled:
        if error is not None:
            raise error
        return
    messages: list = [None] * info.world_size
    dist.all_gather_object(messages, None if error is None else f"{type(error).__name__}: {error}")
    failed = next(((rank, m) for rank, m in enumerate(messages) if m is not None), None)
    if error is not None:
        # The main process says its own error, or the first failed rank's as PeerFailed.
        if info.is_main or messages[info.rank] == failed[1]:
            setattr(error, _SAID_BY_MAIN, True)
        raise error
    if failed is not None:
        peer_failed = PeerFailed(f"process {failed[0]} of {info.world_size} failed: {failed[1]}")
        setattr(peer_failed, _SAID_BY_MAIN, not info.is_main)
        raise peer_failed


@contextlib.contextmanager
def together(info: DistInfo):
    """Run the block on every rank, then meet (a barrier): an exception in it on any rank ends the
    block with an exception on every rank (:func:`share_failure`), instead of leaving the others
    waiting in their next collective until the backend's timeout."""
    try:
        yield
    except Exception as exc:
        share_failure(exc, info)
        raise
    share_failure(None, info)


def agreed_minimum(value: int, info: DistInfo) -> int:
    """The smallest of every rank's ``value``, on every rank."""
    return _agreed(value, info, dist.ReduceOp.MIN)


def agreed_maximum(value: int, info: DistInfo) -> int:
    """The largest of every rank's ``value``, on every rank."""
    return _agreed(value, info, dist.ReduceOp.MAX)


def _agreed(value: int, info: DistInfo, op) -> int:
    if not info.enabled:
        return value
    tensor = torch.tensor([value], dtype=torch.int64, device=info.device)
    dist.all_reduce(tensor, op=op)
    return int(tensor.item())


def gather_objects(items: list, info: DistInfo) -> list:
    """Concatenation of every rank's ``items`` (picklable objects), on every rank."""
    if not info.enabled:
        return list(items)
    gathered: list = [None] * info.world_size
    dist.all_gather_object(gathered, list(items))
    return [item for part in gathered for item in part]


def mean_over_ranks(value: float, info: DistInfo) -> float:
    if not info.enabled:
        return value
    tensor = torch.tensor([value], dtype=torch.float64, device=info.device)
    dist.all_reduce(tensor)
    return float(tensor.item()) / info.world_size
