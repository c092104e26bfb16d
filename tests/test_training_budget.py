"""Fitting the schedule to a time budget, with given step times (no training)."""

from __future__ import annotations

import types

import pytest
import torch
from tqdm import tqdm

from evstereo.training.distributed import DistInfo
from evstereo.training.trainer import (
    BUDGET_CALIBRATION_SHARE,
    BUDGET_SAFETY,
    BUDGET_WARMUP_STEPS,
    _RunClock,
    _Trainer,
)


def fitted_schedule(step_seconds, budget_s: float) -> tuple[int | None, int]:
    """Run the budget's calibration over steps taking ``step_seconds(k)`` seconds (k = 1, 2, ...):
    the step at which the schedule was fitted (None: never) and its fitted length."""
    trainer = types.SimpleNamespace(
        step=0, thread_trial=None, total_steps=10**6, info=DistInfo(0, 1, 0, torch.device("cpu"))
    )
    trainer._fit_schedule = lambda *args: _Trainer._fit_schedule(trainer, *args)
    clock, elapsed, fitted_at = _RunClock(first_step=0), 0.0, None
    with tqdm(disable=True) as bar:
        while elapsed < budget_s and fitted_at is None:
            trainer.step += 1
            elapsed += step_seconds(trainer.step)
            _Trainer._calibrate(trainer, clock, elapsed, budget_s, bar)
            if trainer.total_steps != 10**6:
                fitted_at = trainer.step
    return fitted_at, trainer.total_steps


def test_fast_steps_are_measured_over_a_tenth_of_the_budget():
    """Steps of 0.5 s, one of them 10 s (a slow moment): measured over its first 20 steps the run
    would plan for half the steps it can make; measured over a tenth of the budget, for three quarters."""
    budget = 600.0

    def step_seconds(k: int) -> float:
        return 10.0 if k == BUDGET_WARMUP_STEPS + 3 else 0.5

    fitted_at, total = fitted_schedule(step_seconds, budget)
    window = fitted_at - BUDGET_WARMUP_STEPS
    first_estimate = (10.0 + 19 * 0.5) / 20  # s per step over the first 20 steps
    assert window == pytest.approx(BUDGET_CALIBRATION_SHARE * budget / first_estimate, abs=1)
    possible = fitted_at + (budget - (fitted_at * 0.5 + 9.5)) / 0.5  # the steps that really fit
    twenty_steps_in = BUDGET_WARMUP_STEPS + 20
    twenty_step_plan = (
        twenty_steps_in + (budget - (twenty_steps_in * 0.5 + 9.5)) / first_estimate * BUDGET_SAFETY
    )
    assert twenty_step_plan < 0.5 * possible
    assert 0.7 * possible < total <= BUDGET_SAFETY * possible


def test_slow_steps_are_measured_over_twenty_steps():
    budget = 60.0
    fitted_at, total = fitted_schedule(lambda k: 1.0, budget)
    assert fitted_at == BUDGET_WARMUP_STEPS + 20
    assert total == fitted_at + int((budget - fitted_at) * BUDGET_SAFETY)
