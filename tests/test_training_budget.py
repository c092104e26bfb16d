"""Fitting the schedule to a time budget, with given step times (no training)."""

from __future__ import annotations

import types

import pytest
import torch
from tqdm import tqdm

from evstereo.training.distributed import DistInfo
from evstereo.training.schedule import cosine_progress, warmup_cosine_factor
from evstereo.training.trainer import (
    BUDGET_CALIBRATION_SHARE,
    BUDGET_SAFETY,
    BUDGET_WARMUP_STEPS,
    _RunClock,
    _Trainer,
)

UNFITTED = 10**6  # the schedule's length before the first fit (epochs x steps per epoch)
WARMUP = 10


def budget_run(step_seconds, budget_s: float, until_first_fit: bool = False):
    """Run the budget's calibration over steps taking ``step_seconds(k)`` seconds (k = 1, 2, ...),
    as the trainer does, until the budget or the schedule ends. Returns the trainer's state, the
    step of the first fit (None: never), the seconds spent and the learning-rate factor of every
    step before and after each fit."""
    trainer = types.SimpleNamespace(
        step=0,
        thread_trial=None,
        total_steps=UNFITTED,
        warmup_steps=WARMUP,
        schedule_anchor=None,
        info=DistInfo(0, 1, 0, torch.device("cpu")),
    )
    trainer._fit_schedule = lambda *args: _Trainer._fit_schedule(trainer, *args)

    def factor() -> float:
        return warmup_cosine_factor(trainer.step, WARMUP, trainer.total_steps, 0.0, trainer.schedule_anchor)

    clock, elapsed, first_fit, jumps = _RunClock(first_step=0), 0.0, None, []
    with tqdm(disable=True) as bar:
        while elapsed < budget_s and trainer.step < trainer.total_steps:
            trainer.step += 1
            elapsed += step_seconds(trainer.step)
            before, total = factor(), trainer.total_steps
            _Trainer._calibrate(trainer, clock, elapsed, budget_s, bar)
            if trainer.total_steps != total:
                jumps.append((before, factor()))
                first_fit = first_fit or trainer.step
                if until_first_fit:
                    break
    return trainer, first_fit, elapsed, jumps


def test_fast_steps_are_measured_over_a_tenth_of_the_budget():
    """Steps of 0.5 s, one of them 10 s (a slow moment): measured over its first 20 steps the run
    would plan for half the steps it can make; measured over a tenth of the budget, for three quarters."""
    budget = 600.0

    def step_seconds(k: int) -> float:
        return 10.0 if k == BUDGET_WARMUP_STEPS + 3 else 0.5

    trainer, fitted_at, _, _ = budget_run(step_seconds, budget, until_first_fit=True)
    window = fitted_at - BUDGET_WARMUP_STEPS
    first_estimate = (10.0 + 19 * 0.5) / 20  # s per step over the first 20 steps
    assert window == pytest.approx(BUDGET_CALIBRATION_SHARE * budget / first_estimate, abs=1)
    possible = fitted_at + (budget - (fitted_at * 0.5 + 9.5)) / 0.5  # the steps that really fit
    twenty_steps_in = BUDGET_WARMUP_STEPS + 20
    twenty_step_plan = (
        twenty_steps_in + (budget - (twenty_steps_in * 0.5 + 9.5)) / first_estimate * BUDGET_SAFETY
    )
    assert twenty_step_plan < 0.5 * possible
    assert 0.7 * possible < trainer.total_steps <= BUDGET_SAFETY * possible


def test_slow_steps_are_measured_over_twenty_steps():
    budget = 60.0
    trainer, fitted_at, _, _ = budget_run(lambda k: 1.0, budget, until_first_fit=True)
    assert fitted_at == BUDGET_WARMUP_STEPS + 20
    assert trainer.total_steps == fitted_at + int((budget - fitted_at) * BUDGET_SAFETY)


@pytest.mark.parametrize("later", [0.6, 0.4], ids=["slowing-down", "speeding-up"])
def test_a_run_whose_speed_drifts_ends_its_cosine_with_its_budget(later):
    """Steps of 0.5 s for the first 30 % of the budget, then ``later`` s: the schedule's end is
    fitted again window by window, so the cosine is finished, near the end of the budget, and the
    learning rate never jumps at a fit."""
    budget = 600.0
    trainer, _, spent, jumps = budget_run(lambda k: 0.5 if k * 0.5 < 0.3 * budget else later, budget)
    assert trainer.step == trainer.total_steps  # the schedule ended, not the budget
    assert cosine_progress(trainer.step, WARMUP, trainer.total_steps, trainer.schedule_anchor) == 1.0
    assert 0.9 * budget < spent <= budget
    assert len(jumps) > 3
    assert all(after == pytest.approx(before, abs=1e-12) for before, after in jumps)
