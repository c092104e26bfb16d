"""DDP training with two real gloo processes under ``torchrun``: SyncBatchNorm sees the whole batch."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from conftest import REPO_ROOT
from evstereo.cli import main
from evstereo.experiment.checkpoint import load_checkpoint

TINY = str(REPO_ROOT / "configs" / "tiny.yaml")


def settings(tiny_tree) -> list[str]:
    """One step of batch 2 on the training split, nothing else."""
    values = [f"data.root={tiny_tree}", "train.batch_size=2", "train.max_steps=1", "data.val_split="]
    return [item for value in values for item in ("--set", value)]


def torchrun(run, tiny_tree, *extra: str) -> None:
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]
    command += ["-m", "evstereo", "train", TINY, *settings(tiny_tree), *extra, "--out", str(run)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]


def running_stats(run) -> dict[str, torch.Tensor]:
    model = load_checkpoint(run / "checkpoints" / "last.pt")["model"]
    return {k: v for k, v in model.items() if k.endswith(("running_mean", "running_var"))}


@pytest.mark.slow
def test_two_processes_train_with_the_batch_statistics_of_one(tiny_tree, tmp_path):
    """Each process holds one of the batch's two samples (the DistributedSampler splits the
    permutation one process would walk), so after one step SyncBatchNorm's running statistics
    are those of one process over the batch of two, and plain BatchNorm's are not."""
    assert main(["train", TINY, *settings(tiny_tree), "--out", str(tmp_path / "one")]) == 0
    torchrun(tmp_path / "synced", tiny_tree)
    torchrun(tmp_path / "plain", tiny_tree, "--set", "train.sync_batchnorm=false")
    one, synced, plain = (running_stats(tmp_path / name) for name in ("one", "synced", "plain"))
    assert one.keys() == synced.keys() == plain.keys() and len(one) > 10
    for name, value in one.items():
        torch.testing.assert_close(synced[name], value, rtol=1e-4, atol=1e-5, msg=name)
    assert any(not torch.allclose(plain[name], value, rtol=1e-3, atol=1e-4) for name, value in one.items())
    records = (tmp_path / "synced" / "metrics.jsonl").read_text().splitlines()
    assert len(records) == 1 and '"step": 1' in records[0]
