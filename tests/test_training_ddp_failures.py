"""Two real gloo processes under ``torchrun``: a time budget ends both together with the same
weights, a failure on one process ends every process with its message, each process gets its own
RNG states back."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
import torch

from conftest import REPO_ROOT
from evstereo.config import ConfigError
from evstereo.locking import FolderLock
from evstereo.training.distributed import said_by_main, same_on_every_rank

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")
WORKER = str(REPO_ROOT / "tests" / "ddp_worker.py")
TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]


def run_two(args: list[str], timeout: int = 600) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO_ROOT / "src")}
    return subprocess.run([*TORCHRUN, *args], capture_output=True, text=True, timeout=timeout, env=env)


def overrides(tiny_tree, *values: str) -> list[str]:
    return [f"data.root={tiny_tree}", "train.batch_size=2", "data.val_split=", *values]


def our_lines(stderr: str) -> list[str]:
    """The lines of ``evstereo CMD: ...`` messages in the shared stderr of two processes (split at
    each message, not at line ends, in case two writes ran into each other); torchrun's are left out."""
    firsts = (part.split("\n", 1)[0] for part in stderr.split("evstereo ")[1:])
    return ["evstereo " + first for first in firsts if re.match(r"[a-z-]+: ", first)]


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
def test_a_refusal_on_the_main_process_ends_every_process_with_its_message_said_once(tiny_tree, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    with FolderLock(run, "the test"):
        args = ["-m", "evstereo", "train", TINY, "--out", str(run)]
        done = run_two(
            args + [item for value in overrides(tiny_tree) for item in ("--set", value)], timeout=300
        )
    assert done.returncode != 0
    # Rank 0 says its refusal; rank 1, which learnt it as "process 0 of 2 failed: ...", stays silent.
    lines = our_lines(done.stderr)
    assert len(lines) == 1, done.stderr[-4000:]
    assert lines[0].startswith(f"evstereo train: error: {run} is in use by another"), lines


@pytest.mark.slow
def test_a_config_refused_under_torchrun_is_said_once_and_ends_both_processes(tiny_tree, tmp_path):
    run = tmp_path / "run"
    args = ["-m", "evstereo", "train", TINY, "--out", str(run), "--set", "optim.lr=.inf"]
    done = run_two([*args, "--set", f"data.root={tiny_tree}"], timeout=120)
    assert done.returncode != 0
    assert our_lines(done.stderr) == [
        f"evstereo train: error: {TINY}: optim.lr: must be a finite number, got inf"
    ]
    assert not run.exists()


@pytest.mark.slow
def test_each_process_restores_its_own_rng_states(tmp_path):
    done = run_two([WORKER, "rng", str(tmp_path)], timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    draws = [torch.load(tmp_path / f"rng{r}.pt", weights_only=True) for r in (0, 1)]
    for draw in draws:
        torch.testing.assert_close(draw["restored"], draw["expected"], rtol=0, atol=0)
    assert not torch.allclose(draws[0]["expected"], draws[1]["expected"])


@pytest.mark.parametrize(
    ("rank", "group_rank", "silent"),
    [("1", "0", True), ("0", "0", False), ("3", "1", False)],
    ids=["another-rank-of-the-main-node", "the-main-process", "a-rank-of-another-node"],
)
def test_a_refusal_before_the_process_group_is_left_to_the_main_process_of_its_node(
    monkeypatch, rank, group_rank, silent
):
    """Ranks on rank 0's node read the same arguments and files as rank 0; another node may not."""
    monkeypatch.setenv("WORLD_SIZE", "4")
    monkeypatch.setenv("RANK", rank)
    monkeypatch.setenv("GROUP_RANK", group_rank)
    with pytest.raises(ConfigError) as raised, same_on_every_rank():
        raise ConfigError("configs/tiny.yaml: optim.lr: must be a finite number, got inf")
    wrapped = ValueError("what a command raised from it")
    wrapped.__cause__ = raised.value
    assert said_by_main(raised.value) is said_by_main(wrapped) is silent
    assert not said_by_main(ConfigError("an error of this process alone"))
