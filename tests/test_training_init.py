"""``train --init``: a new run from the weights of a checkpoint or shipped model of the same shape."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from evstereo.cli import main
from evstereo.experiment.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[1]


def train_args(tiny_tree, out, *extra) -> list[str]:
    config = str(REPO / "configs" / "tiny.yaml")
    return ["train", config, "--out", str(out), "--set", f"data.root={tiny_tree}", *extra]


@pytest.mark.parametrize(
    "init, message",
    [
        ("no-such-model", "no-such-model"),
        ("NOTAMODEL", "not an evstereo checkpoint"),
        ("GUIDED", "another shape"),
    ],
)
def test_bad_init_weights_are_refused_before_anything_is_written(
    tiny_tree, untrained_checkpoint, tmp_path, capsys, init, message
):
    if init == "NOTAMODEL":
        init = tmp_path / "notes.pt"
        torch.save({"hello": 1}, init)
    elif init == "GUIDED":
        out = tmp_path / "guided"
        guided = [
            "--set",
            "model.hint_cost=true",
            "--set",
            "model.hint_refinement=true",
            "--set",
            "train.max_steps=1",
        ]
        assert main(train_args(tiny_tree, out, *guided)) == 0
        init = out / "checkpoints" / "last.pt"
    run = tmp_path / "run"
    assert main(train_args(tiny_tree, run, "--init", str(init))) == 2
    assert message in capsys.readouterr().err
    assert not run.exists()


def test_a_run_starts_from_the_given_weights(tiny_tree, untrained_checkpoint, tmp_path):
    run = tmp_path / "run"
    settings = ["--set", "train.max_steps=1", "--set", "optim.lr=1e-12", "--init", str(untrained_checkpoint)]
    assert main(train_args(tiny_tree, run, *settings)) == 0
    trained = load_checkpoint(run / "checkpoints" / "last.pt")
    initial = load_checkpoint(untrained_checkpoint)
    assert trained["step"] == 1 and trained["config"]["train"]["init_from"] == str(untrained_checkpoint)
    for name, value in initial["model"].items():
        if value.is_floating_point() and "running" not in name:
            torch.testing.assert_close(trained["model"][name], value, atol=1e-6, rtol=0)


def test_init_and_resume_together_are_refused(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path), "--init", "small-synthetic"]) == 2
    assert "not both" in capsys.readouterr().err
