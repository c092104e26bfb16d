"""How many threads torch uses on the CPU: measured on the machine at hand, overridable by ``EVSTEREO_NUM_THREADS``.

On a CPU, OpenMP threads that share cores with other busy processes wait for each other at every
parallel region, so more threads is not always faster; but a DataLoader worker that makes a small
sample in a few milliseconds does not keep a core busy either. A guess from the machine
(:func:`choose_threads`: the cores this process may use, minus the DataLoader worker processes,
minus the load of the rest of the machine) sets the count a run starts with; a single-process CPU
run of at least :data:`TRIAL_MIN_STEPS` steps then times its own steps at that count and at all
cores (:class:`ThreadTrial`) and keeps the faster (:func:`pick_threads`). On CUDA the CPU threads
matter little and are left as they are.

Float rounding depends on the thread count (parallel reductions split differently), so a run whose
count was measured is reproducible to float tolerance; set ``EVSTEREO_NUM_THREADS`` for bitwise
reproducible runs (short runs, below :data:`TRIAL_MIN_STEPS`, keep their first count too).
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Mapping, Sequence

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


#: Runs shorter than this keep the count :func:`choose_threads` gives: the trial would not pay.
TRIAL_MIN_STEPS = 200
#: The trial's steps: from step ``TRIAL_START_STEP`` of the run (the first steps allocate and warm
#: caches), ``TRIAL_ROUNDS`` rounds of one block of ``TRIAL_BLOCK_STEPS`` steps per candidate.
TRIAL_START_STEP = 2
TRIAL_BLOCK_STEPS = 3
TRIAL_ROUNDS = 3
#: A larger thread count is kept only when it is at least this much faster (a smaller count leaves
#: room to the rest of the machine and suffers less when its load rises).
TRIAL_MARGIN = 0.05
#: A count whose step takes this many times the best median of another is dropped from the trial
#: at once: on a loaded machine OpenMP threads that wait for each other can make a step 10x slower,
#: and the trial's remaining blocks at that count would cost minutes.
TRIAL_GIVE_UP = 2.0


def pick_threads(seconds: Mapping[int, Sequence[float]], margin: float = TRIAL_MARGIN) -> int:
    """The thread count whose steps were fastest: the smallest median seconds per step.

    Args:
        seconds: thread count -> the step times measured with it (seconds, at least one each).
        margin: a larger count must beat every smaller one's median by this fraction to be kept.

    Raises:
        ValueError: no timings, or a count without any.
    """
    if not seconds or any(len(times) == 0 for times in seconds.values()):
        raise ValueError(f"every thread count needs at least one step time, got {dict(seconds)}")
    medians = {count: statistics.median(times) for count, times in seconds.items()}
    best = min(medians)
    for count in sorted(medians)[1:]:
        if medians[count] < medians[best] * (1.0 - margin):
            best = count
    return best


class ThreadTrial:
    """Times the steps of a run at each candidate thread count, then sets torch to the fastest.

    The trial covers the run's steps ``start`` to ``start + rounds * len(candidates) * block``:
    blocks of ``block`` consecutive steps at one count, the candidates taking turns (the order
    flips every round, so a load that rises or falls during the trial favours none). A step's time
    is the wall time from the end of the previous step to the end of this one, the wait for its
    batch included; the first step of each block is not counted (its batch was prepared while the
    previous block ran), except that any step, the first of a block too, that takes
    :data:`TRIAL_GIVE_UP` times the best median of another count drops its count from the rest of
    the trial (its time is kept as its evidence). The trainer calls :meth:`before_step` and
    :meth:`after_step` around every step; once the trial is over :attr:`choice` holds the count kept
    and :attr:`seconds` the times.
    """

    def __init__(
        self,
        candidates: Sequence[int],
        start: int = TRIAL_START_STEP,
        block: int = TRIAL_BLOCK_STEPS,
        rounds: int = TRIAL_ROUNDS,
    ):
        if len(set(candidates)) < 2 or min(candidates) < 1 or block < 2 or rounds < 1:
            raise ValueError(
                f"a thread trial needs two or more positive counts, blocks of 2+ steps and a round, got "
                f"candidates={list(candidates)}, block={block}, rounds={rounds}"
            )
        ordered = sorted(set(candidates))
        self.schedule: list[int] = []
        for round_index in range(rounds):
            for count in ordered if round_index % 2 == 0 else ordered[::-1]:
                self.schedule.extend([count] * block)
        self.start, self.block = start, block
        self.seconds: dict[int, list[float]] = {count: [] for count in ordered}
        self.choice: int | None = None
        self._last_end: float | None = None

    @property
    def end(self) -> int:
        """The first step after the trial."""
        return self.start + len(self.schedule)

    def before_step(self, step: int) -> None:
        """Set torch's threads for step ``step`` (steps done so far in this run)."""
        if self.start <= step < self.end:
            torch.set_num_threads(self.schedule[step - self.start])

    def after_step(self, step: int, now: float | None = None) -> int | None:
        """Record step ``step``'s end; on the trial's last step, set and return the chosen count."""
        now = time.perf_counter() if now is None else now
        position = step - self.start
        if 0 <= position < len(self.schedule) and self._last_end is not None:
            count, seconds = self.schedule[position], now - self._last_end
            if self._too_slow(count, seconds):
                self.seconds[count].append(seconds)
                self.schedule = self.schedule[: position + 1] + [
                    c for c in self.schedule[position + 1 :] if c != count
                ]
                if len(set(self.schedule[position + 1 :])) < 2:  # one count left: nothing to compare
                    self.schedule = self.schedule[: position + 1]
            elif position % self.block:
                self.seconds[count].append(seconds)
        self._last_end = now
        if position == len(self.schedule) - 1:
            self.choice = pick_threads(self.seconds)
            torch.set_num_threads(self.choice)
            return self.choice
        return None

    def _too_slow(self, count: int, seconds: float) -> bool:
        others = [
            statistics.median(times) for other, times in self.seconds.items() if other != count and times
        ]
        return bool(others) and seconds > TRIAL_GIVE_UP * min(others)


def plan_thread_trial(
    device: torch.device, loader_workers: int, processes: int, steps: int
) -> ThreadTrial | None:
    """The trial for a run of ``steps`` steps, or None where the count stays as it is: not a CPU,
    several processes (their steps wait for each other), ``EVSTEREO_NUM_THREADS`` set, a run
    shorter than :data:`TRIAL_MIN_STEPS`, or a single core. Candidates: the count
    :func:`choose_threads` gives and all cores."""
    if device.type != "cpu" or processes != 1 or THREADS_ENV in os.environ or steps < TRIAL_MIN_STEPS:
        return None
    candidates = {choose_threads(loader_workers, processes), available_cores()}
    return ThreadTrial(sorted(candidates)) if len(candidates) > 1 else None
