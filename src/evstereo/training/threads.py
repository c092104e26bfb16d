"""How many threads torch uses on the CPU: chosen from the machine, overridable by ``EVSTEREO_NUM_THREADS``.

On a CPU, OpenMP threads that share cores with other busy processes wait for each other at every
parallel region: on 2 cores with the other core busy (the DataLoader worker, another job), one
thread ran the demo's training step 3.5x faster than two (``docs/performance.md``). So the policy
gives torch the cores that are free: the cores this process may use, minus the DataLoader worker
processes, minus the load of the rest of the machine (the 1-minute load average), and at least
one. On CUDA the CPU threads matter little and are left as they are.
"""

from __future__ import annotations

import math
import os

import torch

from evstereo.limits import check_thread_count

THREADS_ENV = "EVSTEREO_NUM_THREADS"


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def choose_threads(
    loader_workers: int, processes: int = 1, cores: int | None = None, load: float | None = None
) -> int:
    """Threads for each of ``processes`` training processes, each fed by ``loader_workers`` DataLoader workers.

    Args:
        cores: the cores available (default: :func:`available_cores`).
        load: the machine's load from other processes (default: the 1-minute load average).

    Raises:
        LimitError: ``EVSTEREO_NUM_THREADS`` is set to something other than a whole number from 1
            to 4 per available core (:func:`evstereo.limits.check_thread_count`).
    """
    override = os.environ.get(THREADS_ENV)
    if override is not None:
        return check_thread_count(override, THREADS_ENV)
    cores = available_cores() if cores is None else cores
    load = os.getloadavg()[0] if load is None else load
    free = cores - load - processes * loader_workers
    return max(1, min(cores // processes, math.floor(free / processes + 0.5)))


def apply_thread_policy(device: torch.device, loader_workers: int, processes: int = 1) -> int:
    """Set torch's CPU threads by :func:`choose_threads` (CPU devices, or when the variable is set);
    returns the count in use."""
    if device.type == "cpu" or THREADS_ENV in os.environ:
        torch.set_num_threads(choose_threads(loader_workers, processes))
    return torch.get_num_threads()
