"""Fitting the schedule to a time budget, with given step times (no training)."""

from __future__ import annotations

import io
import types

import pytest
import torch
import tqdm.std

from evstereo.training import progress
from evstereo.training.distributed import DistInfo
from evstereo.training.progress import TrainingProgress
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
    with TrainingProgress(UNFITTED, 0, budget_s, steps_known=False, desc="", disable=True) as bar:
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


def test_fast_steps_are_measured_over_a_tenth_of_the_budget(monkeypatch):
    """Steps of 0.5 s, one of them 10 s (a slow moment): measured over its first 20 steps the run
    would plan for half the steps it can make; measured over a tenth of the budget, for three quarters."""
    from evstereo.training import trainer as trainer_module

    budget = 600.0

    def step_seconds(k: int) -> float:
        return 10.0 if k == BUDGET_WARMUP_STEPS + 3 else 0.5

    trainer, fitted_at, _, _ = budget_run(step_seconds, budget, until_first_fit=True)
    window = fitted_at - BUDGET_WARMUP_STEPS
    first_estimate = (10.0 + 19 * 0.5) / 20  # s per step over the first 20 steps
    assert window == pytest.approx(BUDGET_CALIBRATION_SHARE * budget / first_estimate, abs=1)
    possible = fitted_at + (budget - (fitted_at * 0.5 + 9.5)) / 0.5  # the steps that really fit
    assert 0.7 * possible < trainer.total_steps <= BUDGET_SAFETY * possible
    # The same run with no share of the budget to measure over (the window its 20 steps alone):
    # the trainer's own plan, fitted after those 20 steps, is under half of what fits.
    monkeypatch.setattr(trainer_module, "BUDGET_CALIBRATION_SHARE", 0.0)
    twenty_step, twenty_fitted_at, _, _ = budget_run(step_seconds, budget, until_first_fit=True)
    assert twenty_fitted_at == BUDGET_WARMUP_STEPS + 20
    assert twenty_step.total_steps < 0.5 * possible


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


def test_a_budgeted_run_counts_the_budget_until_its_steps_are_known_then_the_fitted_steps(monkeypatch):
    """The bar's total and ETA are right from the first step: the budget's seconds, then the
    fitted schedule's steps at the run's mean speed; never the unfitted epochs' steps."""
    now = [1000.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: now[0])  # tqdm's clock
    monkeypatch.setattr(progress.time, "perf_counter", lambda: now[0])
    shown = io.StringIO()
    with TrainingProgress(UNFITTED, 0, 600.0, steps_known=False, desc="train demo", file=shown) as bar:
        now[0] += 2.0
        bar.advance(1, loss="1.000")
        text = str(bar.bar)
        assert bar.bar.total == 600 and bar.bar.unit == "s"
        assert "2/600 s of the budget [00:02<09:58" in text and "step=1" in text and "loss=1.000" in text
        assert str(UNFITTED) not in text
        now[0] += 60.0
        bar.advance(30, loss="0.500")
        assert "62/600 s of the budget [01:02<08:58" in str(bar.bar)
        bar.steps_known(1200, 30)  # 30 steps in 62 s: 1,170 steps to go take 2,418 s
        text = str(bar.bar)
        assert bar.bar.unit == "step" and "30/1200 [01:02<40:18" in text
        assert "step=" not in text and "loss=0.500" in text
        now[0] += 2.0
        bar.advance(31, loss="0.400")
        assert "31/1200 [01:04<40:13" in str(bar.bar)


def test_a_run_with_known_steps_counts_steps_from_where_it_resumes(monkeypatch):
    now = [50.0]
    monkeypatch.setattr(tqdm.std, "time", lambda: now[0])
    monkeypatch.setattr(progress.time, "perf_counter", lambda: now[0])
    with TrainingProgress(100, 40, 600.0, steps_known=True, desc="train", file=io.StringIO()) as bar:
        now[0] += 10.0
        bar.advance(50, loss="1.0")
        # 10 steps of this run in 10 s: 50 steps to go take 50 s (the 40 before the resume do not count).
        assert bar.bar.unit == "step" and "50/100 [00:10<00:50" in str(bar.bar)
