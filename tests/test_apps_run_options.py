"""``evaluate`` / ``submit`` ``--device auto``, ``--precision`` and ``--workers``: resolved per device,
bad values refused in one line naming them, and bf16 autocast really used."""

from __future__ import annotations

import warnings

import pytest
import torch

from evstereo.apps.evaluate import evaluate_checkpoint
from evstereo.cli import main
from evstereo.experiment.device import DeviceError, RunOptions, default_workers


def test_auto_resolves_to_what_this_machine_has():
    device, amp, workers = RunOptions().resolve()
    assert device.type == ("cuda" if torch.cuda.is_available() else "cpu")
    assert amp == "off" and workers == default_workers(device)
    assert default_workers(torch.device("cpu")) == 0 and default_workers(torch.device("cuda", 0)) >= 1
    assert RunOptions("cpu", "bf16", 2).resolve() == (torch.device("cpu"), "bf16", 2)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (RunOptions("cpu", "fp16"), "--precision fp16 runs on CUDA only, not on cpu"),
        (RunOptions("cpu", "int8"), "--precision must be one of fp32, bf16, fp16, got 'int8'"),
        (RunOptions("cpu", workers=-1), "--workers must be >= 0, got -1"),
        (RunOptions("cpu", workers=10_000), "--workers must be <= 64, got 10000"),
        (RunOptions("cpu", batch_size=0), "--batch-size must be >= 1, got 0"),
        (RunOptions("tpu"), "unknown device 'tpu'"),
    ],
)
def test_bad_run_options_name_the_value(options, message):
    with pytest.raises(DeviceError, match=message):
        options.resolve()


def test_evaluate_under_bf16_autocast_runs_the_network_in_bfloat16(
    untrained_checkpoint, tiny_tree, monkeypatch
):
    seen = []
    original = torch.nn.functional.conv2d

    def recording(input, *args, **kwargs):
        seen.append(input.dtype)
        return original(input, *args, **kwargs)

    monkeypatch.setattr(torch.nn.functional, "conv2d", recording)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # this CPU may lack native bfloat16
        result = evaluate_checkpoint(untrained_checkpoint, tiny_tree, "test", run=RunOptions("cpu", "bf16"))
    assert result["frames"] > 0
    assert torch.bfloat16 in seen


def test_the_commands_refuse_fp16_on_the_cpu_in_one_line(untrained_checkpoint, tiny_tree, tmp_path, capsys):
    args = ["evaluate", str(untrained_checkpoint), "--data", str(tiny_tree), "--split", "test"]
    assert main([*args, "--device", "cpu", "--precision", "fp16"]) == 2
    assert "--precision fp16 runs on CUDA only" in capsys.readouterr().err
    out = tmp_path / "s.zip"
    args = ["submit", str(untrained_checkpoint), "--dsec-root", str(tiny_tree), "--out", str(out)]
    assert main([*args, "--device", "cpu", "--workers", "-3"]) == 2
    assert "--workers must be >= 0, got -3" in capsys.readouterr().err and not out.exists()
