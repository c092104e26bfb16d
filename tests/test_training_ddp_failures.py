"""Two real gloo processes under ``torchrun``: a time budget ends both together with the same
weights, a failure on one process ends every process with its message, each process gets its own
RNG states back."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from conftest import REPO_ROOT
from evstereo.locking import FolderLock

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")
WORKER = str(REPO_ROOT / "tests" / "ddp_worker.py")
TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]


def run_two(args: list[str], timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([*TORCHRUN, *args], capture_output=True, text=True, timeout=timeout, env=env)


def overrides(tiny_tree, *values: str) -> list[str]:
    return [f"data.root={tiny_tree}", "train.batch_size=2", "data.val_split=", *values]


@pytest.mark.slow
def test_a_time_budget_ends_both_processes_together_with_the_same_weights(tiny_tree, tmp_path):
    """Rank 1's clock runs 20 % faster: alone, it would plan fewer steps than rank 0 and leave the
    loop while rank 0 waits in its next all-reduce. The schedule length is agreed instead."""
    settings = overrides(tiny_tree, "train.epochs=1000", "train.time_budget_s=20")
    done = run_two([WORKER, "budget", str(tmp_path / "run"), str(tmp_path), *settings])
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in (0, 1)]
    assert ranks[0]["steps"] == ranks[1]["steps"] == ranks[0]["total_steps"] == ranks[1]["total_steps"]
    assert ranks[0]["steps"] > 25  # the schedule was fitted (after 25 steps) to the budget
    for name, value in ranks[0]["model"].items():
        assert torch.equal(ranks[1]["model"][name], value), name
    assert not torch.equal(ranks[0]["rng"], ranks[1]["rng"])  # own dropout masks per process


@pytest.mark.slow
def test_a_refusal_on_the_main_process_ends_every_process_with_its_message(tiny_tree, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    with FolderLock(run, "the test"):
        args = ["-m", "evstereo", "train", TINY, "--out", str(run)]
        done = run_two(
            args + [item for value in overrides(tiny_tree) for item in ("--set", value)], timeout=300
        )
    assert done.returncode != 0
    # The two processes share one standard error: split at each message, not at line ends.
    lines = ["evstereo train:" + part.split("\n", 1)[0] for part in done.stderr.split("evstereo train:")[1:]]
    assert len(lines) == 2, done.stderr[-4000:]
    assert any("process 0 of 2 failed: FolderInUseError" in line for line in lines)
    assert all(str(run) in line for line in lines)


@pytest.mark.slow
def test_each_process_restores_its_own_rng_states(tmp_path):
    done = run_two([WORKER, "rng", str(tmp_path)], timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    draws = [torch.load(tmp_path / f"rng{r}.pt", weights_only=True) for r in (0, 1)]
    for draw in draws:
        torch.testing.assert_close(draw["restored"], draw["expected"], rtol=0, atol=0)
    assert not torch.allclose(draws[0]["expected"], draws[1]["expected"])
