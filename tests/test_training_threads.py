"""The CPU thread policy of training: free cores, DataLoader workers, load, the override."""

from __future__ import annotations

import pytest
import torch

from evstereo.config import ConfigError
from evstereo.training.threads import THREADS_ENV, apply_thread_policy, choose_threads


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
