"""Paths that would block a read forever (a FIFO) or never end it (``/dev/zero``) are refused
before they are opened: real ``evstereo`` processes, each given a minute, must fail in one line."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import REPO_ROOT


@pytest.mark.parametrize(
    "option, name, kind, what",
    [
        ("--timestamps-file", "fifo.txt", "a FIFO (named pipe)", "timestamps file"),
        ("--timestamps-file", "zero.txt", "a device", "timestamps file"),
        ("--onnx", "fifo.onnx", "a FIFO (named pipe)", "ONNX model"),
    ],
)
def test_predict_refuses_a_path_that_would_never_finish_reading(
    option, name, kind, what, tiny_tree, untrained_checkpoint, tmp_path
):
    os.mkfifo(tmp_path / "fifo.txt")
    os.mkfifo(tmp_path / "fifo.onnx")
    (tmp_path / "zero.txt").symlink_to("/dev/zero")
    events = tiny_tree / "test" / "synth_planes_test_00" / "events"
    argv = ["predict", str(untrained_checkpoint), str(events / "left" / "events.h5")]
    argv += [
        str(events / "right" / "events.h5"),
        "--out",
        str(tmp_path / "out"),
        option,
        str(tmp_path / name),
    ]
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT / "src")}
    result = subprocess.run(
        [sys.executable, "-m", "evstereo", *argv], env=env, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2, result.stderr[-2000:]
    assert result.stderr.strip().splitlines() == [
        f"evstereo predict: error: {tmp_path / name}: is {kind}, not a regular file: cannot be read as the {what}"
    ]
    assert not (tmp_path / "out").exists()
