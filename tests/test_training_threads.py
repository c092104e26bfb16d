"""The CPU thread policy of training: free cores, DataLoader workers, load, the override."""

from __future__ import annotations

import math

import pytest
import torch

from conftest import REPO_ROOT
from evstereo.cli import main
from evstereo.config import ConfigError
from evstereo.training import threads as threads_module
from evstereo.training.run_dir import read_metrics
from evstereo.training.threads import (
    THREADS_ENV,
    TRIAL_MIN_STEPS,
    ThreadTrial,
    apply_thread_policy,
    choose_threads,
    pick_threads,
    plan_thread_trial,
)


@pytest.fixture(autouse=True)
def no_override(monkeypatch):
    monkeypatch.delenv(THREADS_ENV, raising=False)


@pytest.mark.parametrize(
    "workers, processes, cores, load, expected",
    [
        (1, 1, 2, 0.0, 1),  # the demo on 2 cores: one core computes, the other loads
        (0, 1, 2, 0.0, 2),
        (0, 1, 2, 1.2, 1),  # another job holds a core
        (2, 1, 16, 0.0, 14),
        (2, 1, 16, 4.3, 10),
        (1, 1, 2, 7.0, 1),  # never fewer than one
        (1, 2, 8, 0.0, 3),  # two training processes share the cores
        (0, 1, 4, 0.0, 4),  # never more than the cores
    ],
)
def test_threads_are_the_free_cores(workers, processes, cores, load, expected):
    assert choose_threads(workers, processes, cores=cores, load=load) == expected


def test_the_environment_variable_overrides_the_policy(monkeypatch):
    monkeypatch.setenv(THREADS_ENV, "3")
    assert choose_threads(1, cores=2, load=5.0) == 3


@pytest.mark.parametrize("value", ["0", "two", "-1", ""])
def test_a_bad_override_is_an_error_naming_the_variable(monkeypatch, value):
    monkeypatch.setenv(THREADS_ENV, value)
    with pytest.raises(ConfigError, match=THREADS_ENV):
        choose_threads(1)


def test_the_policy_sets_torch_threads_on_the_cpu(monkeypatch):
    saved = torch.get_num_threads()
    monkeypatch.setenv(THREADS_ENV, "1")
    try:
        assert apply_thread_policy(torch.device("cpu"), 0) == 1
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(saved)


@pytest.mark.parametrize(
    "seconds, expected",
    [
        ({1: [0.50, 0.52, 0.51], 2: [0.30, 0.31, 0.90]}, 2),  # two threads faster: kept (median, not mean)
        ({1: [0.30, 0.31, 0.29], 2: [0.45, 0.50, 0.47]}, 1),  # the loader or the load slows two threads
        ({1: [0.40], 2: [0.39]}, 1),  # within the margin: the smaller count
        ({1: [0.40], 2: [0.30], 4: [0.29]}, 2),  # four must beat two by the margin too
        ({2: [1.0], 14: [0.5], 16: [0.4]}, 16),
    ],
)
def test_pick_threads_keeps_the_fastest_count(seconds, expected):
    assert pick_threads(seconds) == expected


@pytest.mark.parametrize("seconds", [{}, {1: [0.3], 2: []}])
def test_pick_threads_needs_a_time_per_count(seconds):
    with pytest.raises(ValueError, match="at least one step time"):
        pick_threads(seconds)


def run_trial(trial: ThreadTrial, step_seconds) -> list[int]:
    """Drive ``trial`` as the trainer does, with a fake clock; returns the thread count of every step."""
    used, now = [], 0.0
    for step in range(trial.end + 2):
        trial.before_step(step)
        used.append(torch.get_num_threads())
        now += step_seconds(torch.get_num_threads())
        trial.after_step(step, now=now)
    return used


def test_the_trial_alternates_blocks_and_keeps_the_faster_count():
    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        trial = ThreadTrial([2, 1], start=2, block=3, rounds=3)
        used = run_trial(trial, lambda threads: {1: 0.5, 2: 0.3}[threads])
        assert used[:2] == [1, 1]  # before the trial: the count the run started with
        assert used[2:20] == [1, 1, 1, 2, 2, 2, 2, 2, 2, 1, 1, 1, 1, 1, 1, 2, 2, 2]
        assert used[20:] == [2, 2]  # after it: the faster
        assert trial.choice == 2 and torch.get_num_threads() == 2
        # the first step of every block is left out: its time mixes the two counts
        assert trial.seconds == {1: pytest.approx([0.5] * 6), 2: pytest.approx([0.3] * 6)}
    finally:
        torch.set_num_threads(saved)


def test_the_trial_keeps_one_thread_where_two_are_slower():
    saved = torch.get_num_threads()
    try:
        trial = ThreadTrial([1, 2], start=0, block=2, rounds=2)
        run_trial(trial, lambda threads: {1: 0.3, 2: 0.7}[threads])
        assert trial.choice == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(saved)


def test_a_count_far_slower_than_another_is_dropped_at_its_first_step():
    """On a loaded machine two threads can take 10x as long: one such step ends the trial."""
    saved = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        trial = ThreadTrial([1, 2], start=2, block=3, rounds=3)
        used = run_trial(trial, lambda threads: {1: 0.5, 2: 5.0}[threads])
        assert used[2:6] == [1, 1, 1, 2]  # one block at one thread, one step at two
        assert trial.end == 6 and trial.choice == 1
        assert used[6:] == [1] * (len(used) - 6)
        assert trial.seconds == {1: pytest.approx([0.5, 0.5]), 2: pytest.approx([5.0])}
    finally:
        torch.set_num_threads(saved)


@pytest.mark.parametrize(
    "candidates, block, rounds", [([2], 3, 3), ([2, 2], 3, 3), ([0, 2], 3, 3), ([1, 2], 1, 3), ([1, 2], 3, 0)]
)
def test_a_trial_that_cannot_compare_is_refused(candidates, block, rounds):
    with pytest.raises(ValueError, match="thread trial"):
        ThreadTrial(candidates, block=block, rounds=rounds)


def test_a_trial_is_planned_only_for_long_single_process_cpu_runs(monkeypatch):
    monkeypatch.setattr(threads_module, "available_cores", lambda: 2)
    monkeypatch.setattr(threads_module.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    cpu = torch.device("cpu")
    trial = plan_thread_trial(cpu, 1, 1, TRIAL_MIN_STEPS)
    assert sorted(trial.seconds) == [1, 2]
    assert plan_thread_trial(cpu, 1, 1, TRIAL_MIN_STEPS - 1) is None  # short runs keep their count
    assert plan_thread_trial(cpu, 1, 2, 10_000) is None  # DDP ranks wait for each other
    assert plan_thread_trial(torch.device("meta"), 1, 1, 10_000) is None
    monkeypatch.setenv(THREADS_ENV, "2")
    assert plan_thread_trial(cpu, 1, 1, 10_000) is None  # the variable wins
    monkeypatch.delenv(THREADS_ENV)
    monkeypatch.setattr(threads_module, "available_cores", lambda: 1)
    assert plan_thread_trial(cpu, 0, 1, 10_000) is None  # nothing to choose from


@pytest.mark.slow
def test_a_training_run_times_both_counts_and_logs_its_choice(tiny_tree, tmp_path, monkeypatch):
    monkeypatch.setattr(threads_module, "TRIAL_MIN_STEPS", 1)
    monkeypatch.setattr(threads_module, "TRIAL_GIVE_UP", math.inf)  # the whole trial, however slow a count
    monkeypatch.setattr(threads_module, "available_cores", lambda: 2)
    monkeypatch.setattr(threads_module.os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    saved = torch.get_num_threads()
    run = tmp_path / "run"
    config = str(REPO_ROOT / "configs" / "tiny.yaml")
    try:
        assert (
            main(
                ["train", config, "--set", f"data.root={tiny_tree}", "--set", "train.max_steps=22"]
                + ["--set", "data.num_workers=1", "--set", "train.val_every_epochs=0", "--out", str(run)]
            )
            == 0
        )
    finally:
        torch.set_num_threads(saved)
    records = read_metrics(run / "metrics.jsonl")
    (choice,) = [r for r in records if r["kind"] == "threads"]
    assert choice["step"] == 20 and choice["threads"] in (1, 2)
    assert choice["s_per_step_1_threads"] > 0 and choice["s_per_step_2_threads"] > 0
    assert [r["step"] for r in records if r["kind"] == "train"] == list(range(1, 23))
