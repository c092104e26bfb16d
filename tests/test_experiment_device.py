"""Mixed precision: bfloat16 autocast on the CPU only when asked for, and a run that trains with it."""

from __future__ import annotations

import warnings

import pytest
import torch

from conftest import REPO_ROOT
from evstereo.cli import main
from evstereo.experiment.device import autocast
from evstereo.training.run_dir import read_metrics

CPU = torch.device("cpu")


@pytest.mark.parametrize("amp", ["off", "auto", "fp16"])
def test_cpu_autocast_is_off_unless_bf16_is_asked_for(amp):
    with autocast(CPU, amp):
        assert not torch.is_autocast_enabled("cpu")


def test_cpu_autocast_bf16_casts_matrix_products():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # this CPU may lack native bfloat16
        with autocast(CPU, "bf16"):
            assert torch.is_autocast_enabled("cpu")
            assert (torch.ones(2, 3) @ torch.ones(3, 2)).dtype == torch.bfloat16


def test_training_with_bf16_autocast_on_the_cpu_logs_finite_losses(tiny_tree, tmp_path):
    run = tmp_path / "run"
    args = ["train", str(REPO_ROOT / "configs" / "tiny.yaml"), "--set", f"data.root={tiny_tree}"]
    args += [
        "--set",
        "train.amp=bf16",
        "--set",
        "train.epochs=1",
        "--set",
        "data.val_split=",
        "--out",
        str(run),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args) == 0
    losses = [r["loss"] for r in read_metrics(run / "metrics.jsonl") if r["kind"] == "train"]
    assert losses and all(torch.isfinite(torch.tensor(losses)))
