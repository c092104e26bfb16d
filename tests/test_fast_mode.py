"""The fast mode (``predict --fast``, the stream's ``fast=True``, ``export --fast``): the network on the
internal grid, its disparity brought back to the frame; and what it refuses."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest
import torch

from evstereo.cli import main
from evstereo.config import ConfigError
from evstereo.data import RepresentationConfig
from evstereo.disparity_io import read_disparity_png
from evstereo.events import Events, read_events
from evstereo.inference.fast_mode import (
    FAST_SCALE,
    events_on_grid,
    internal_size,
    internal_window,
    to_frame_disparity,
    to_frame_grid,
)
from evstereo.inference.onnx_runtime import OnnxDisparityModel
from evstereo.inference.predictor import Predictor, PredictorOptions
from evstereo.inference.stream import StereoStream
from test_inference_export import MISSING, needs_onnx
from test_inference_predictor import sequence_files

RATE_HZ = 40.0


def two_frames_of(checkpoint, events) -> list[str]:
    """``predict`` of the first two frames at :data:`RATE_HZ` of the two cameras' ``events``."""
    return ["predict", str(checkpoint), *map(str, events), "--rate", str(RATE_HZ), "--max-frames", "2"]


def test_internal_size_halves_the_frame():
    assert FAST_SCALE == 0.5
    assert internal_size(480, 640) == (240, 320)
    assert internal_size(48, 64) == (24, 32)
    assert internal_size(1, 1) == (1, 1)


def test_a_per_pixel_window_is_taken_at_the_internal_size():
    per_pixel = RepresentationConfig(num_events=None, events_per_pixel=1.0)
    assert internal_window(per_pixel, 240, 320).events_for(240, 320) == 240 * 320
    assert internal_window(per_pixel, 240, 320).events_for(480, 640) == 240 * 320  # fixed, not per pixel
    absolute = RepresentationConfig(num_events=30_000)
    assert internal_window(absolute, 240, 320) is absolute
    time_window = RepresentationConfig(window="time", window_us=50_000)
    assert internal_window(time_window, 240, 320) is time_window


def test_events_move_to_the_grid_pixel_that_holds_them():
    x = np.array([0, 1, 2, 639, 638], dtype=np.uint16)
    y = np.array([0, 479, 3, 1, 240], dtype=np.uint16)
    t = np.arange(5, dtype=np.int64)
    p = np.array([1, 0, 1, 0, 1], dtype=np.uint8)
    moved = events_on_grid(Events.from_arrays(x, y, t, p, 480, 640), 240, 320)
    assert (moved.height, moved.width) == (240, 320)
    assert moved.x.tolist() == [0, 0, 1, 319, 319]
    assert moved.y.tolist() == [0, 239, 1, 0, 120]
    assert np.array_equal(moved.t, t) and np.array_equal(moved.p, p)


def test_the_disparity_comes_back_in_the_frames_pixels():
    small = np.full((24, 32), 3.0, dtype=np.float32)
    full = to_frame_disparity(small, 48, 64)
    assert full.shape == (48, 64) and full.dtype == np.float32
    np.testing.assert_allclose(full, 6.0, rtol=1e-6)
    ramp = np.tile(np.arange(32, dtype=np.float32), (24, 1))
    assert np.all(np.diff(to_frame_disparity(ramp, 48, 64)[10]) >= 0)


def test_a_grid_map_is_spread_over_the_pixels_it_holds():
    grid = np.arange(6, dtype=np.int8).reshape(2, 3)
    assert to_frame_grid(grid, 4, 6).tolist() == [
        [0, 0, 1, 1, 2, 2],
        [0, 0, 1, 1, 2, 2],
        [3, 3, 4, 4, 5, 5],
        [3, 3, 4, 4, 5, 5],
    ]


def test_the_fast_mode_refuses_hints_and_compile(untrained_checkpoint):
    with pytest.raises(ConfigError, match=r"fast \(--fast\) runs without hints"):
        PredictorOptions(untrained_checkpoint, hints="proxy", fast=True)
    with pytest.raises(ConfigError, match=r"fast \(--fast\) and compiled \(--compile\)"):
        PredictorOptions(untrained_checkpoint, compiled=True, fast=True)


def test_predict_fast_runs_the_network_on_the_internal_grid(untrained_checkpoint, tiny_tree, tmp_path):
    events, maps, calibration = sequence_files(tiny_tree)
    options = PredictorOptions(
        untrained_checkpoint, rectify_maps=tuple(maps), calibration=calibration, fast=True
    )
    predictor = Predictor(options)
    seen = []
    network = predictor.model.network
    handle = network.register_forward_pre_hook(lambda _m, inputs: seen.append(inputs[0]["left_mes"].shape))
    source = predictor.open_recording(*events)
    first, last = source.common_range
    prediction = predictor.predict(source, (first + last) // 2, "middle")
    handle.remove()
    assert seen == [torch.Size([1, 10, 24, 32])]
    assert prediction.disparity.shape == (48, 64) and prediction.depth.shape == (48, 64)
    assert prediction.left_polarity.shape == (48, 64)
    assert np.isfinite(prediction.disparity).all() and prediction.disparity.min() >= 0

    exact = Predictor(
        PredictorOptions(untrained_checkpoint, rectify_maps=tuple(maps), calibration=calibration)
    )
    assert not np.array_equal(
        exact.predict(source, (first + last) // 2, "middle").disparity, prediction.disparity
    )


def test_predict_and_the_stream_take_fast(untrained_checkpoint, tiny_tree, tmp_path):
    events, maps, calibration = sequence_files(tiny_tree)
    common = two_frames_of(untrained_checkpoint, events)
    assert main([*common, "--out", str(tmp_path / "fast"), "--fast"]) == 0
    pngs = sorted((tmp_path / "fast" / "disparity").glob("*.png"))
    assert len(pngs) == 2 and read_disparity_png(pngs[0]).shape == (48, 64)

    stream = StereoStream.from_checkpoint(
        untrained_checkpoint, rate_hz=RATE_HZ, rectify_maps=tuple(maps), calibration=calibration, fast=True
    )
    assert stream.predictor.fast
    frames = []
    for camera, path in zip(("left", "right"), events):
        frames += stream.push(camera, read_events(path, 48, 64))
    assert frames and frames[0].disparity.shape == (48, 64)
    written = read_disparity_png(pngs[0])
    np.testing.assert_allclose(written, frames[0].disparity, atol=1 / 256 + 1e-6)


@pytest.fixture(scope="module")
def exported_fast(untrained_checkpoint, tmp_path_factory) -> tuple[Path, str]:
    if MISSING:
        pytest.skip(f"{', '.join(MISSING)} not installed (pip install evstereo[onnx])")
    path = tmp_path_factory.mktemp("onnx_fast") / "fast.onnx"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        args = [
            "export",
            str(untrained_checkpoint),
            "--onnx",
            str(path),
            "--height",
            "48",
            "--width",
            "64",
            "--fast",
        ]
        assert main(args) == 0
    return path, printed.getvalue()


@needs_onnx
@pytest.mark.slow
def test_an_onnx_graph_of_the_fast_mode_runs_only_in_the_fast_mode(
    exported_fast, untrained_checkpoint, tiny_tree, tmp_path, capsys
):
    path, printed = exported_fast
    assert "inputs 24x32 (the fast mode of 48x64 frames)" in printed
    graph = OnnxDisparityModel(path)
    assert graph.fast_scale == FAST_SCALE and graph.expected_shape("left_mes") == (1, 10, 24, 32)
    events, _, _ = sequence_files(tiny_tree)
    common = two_frames_of(untrained_checkpoint, events)
    assert main([*common, "--out", str(tmp_path / "torch"), "--fast"]) == 0
    assert main([*common, "--out", str(tmp_path / "onnx"), "--fast", "--onnx", str(path)]) == 0
    for png in sorted((tmp_path / "torch" / "disparity").glob("*.png")):
        got = read_disparity_png(tmp_path / "onnx" / "disparity" / png.name)
        np.testing.assert_allclose(got, read_disparity_png(png), atol=1 / 256 + 0.01)
    capsys.readouterr()
    assert main([*common, "--out", str(tmp_path / "refused"), "--onnx", str(path)]) != 0
    assert "exported with --fast" in capsys.readouterr().err
    assert not (tmp_path / "refused").exists()
