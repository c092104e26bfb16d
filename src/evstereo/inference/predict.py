"""``predict``: disparity (and depth) maps from a trained model on your own stereo event recordings.

Inputs are one left and one right event file of the same kind: DSEC ``events.h5`` (read lazily),
Prophesee EVT 2.0 ``.raw`` or ``.npz`` (read whole), read through the
:class:`~evstereo.data.source.StereoEventSource` the data set uses, so a frame's network input is
the data set's sample of it. Rectification, in this order of preference: ``rectify_maps`` given; a
``rectify_map.h5`` beside each DSEC ``events.h5``; maps computed from the ``calibration`` (a DSEC
``cam_to_cam.yaml``); otherwise the events are taken as rectified.

Frames are predicted at the given timestamps, or at ``rate_hz`` over the time both cameras
recorded, each from the window the checkpoint was trained with (or another given here). A frame's
window must lie inside the time both cameras recorded: given timestamps outside are refused, and
rate-spaced frames start once a whole window is recorded. Output::

    OUT/disparity/NNNNNN.png    uint16 = round(disparity * 256) (DSEC convention)
    OUT/color/NNNNNN.png        colour picture of the disparity
    OUT/depth/NNNNNN.npy        float32 depth in metres, 0 where no estimate (with a calibration)
    OUT/timestamps.csv          "# index, timestamp_us"

``OUT`` must be empty or absent unless ``force``, which replaces those files only
(:class:`~evstereo.output_folder.OutputFolder`); nothing is written unless every frame is predicted,
and a model output that is NaN or infinite is an error, never an all-zero PNG.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from evstereo.calibration import StereoCalibration
from evstereo.data.config import RepresentationConfig
from evstereo.data.source import StereoEventSource
from evstereo.disparity_io import write_disparity_png
from evstereo.experiment.device import resolve_device
from evstereo.inference.onnx_runtime import OnnxDisparityModel
from evstereo.inference.predictor import frame_disparity, load_for_prediction
from evstereo.io_utils import atomic_output, atomic_write_text
from evstereo.output_folder import OutputFolder
from evstereo.viz import disparity_to_rgb, write_rgb_png

#: What ``predict`` writes into its output folder (and ``force`` replaces).
PREDICT_OUTPUTS = ("disparity/[0-9]*.png", "color/[0-9]*.png", "depth/[0-9]*.npy", "timestamps.csv")


@dataclass(frozen=True)
class PredictionSummary:
    out_dir: Path
    frames: int
    rectification: str
    depth: bool


def frame_timestamps(
    source: StereoEventSource,
    timestamps: list[int] | None,
    rate_hz: float | None,
    rep: RepresentationConfig | None = None,
) -> list[int]:
    """The given timestamps, or every 1/rate s after the first event both cameras recorded up to the last.

    With ``rep``, given timestamps whose window is not inside the source's common range are refused
    (:meth:`StereoEventSource.window_inside`) and rate-spaced ones are kept only where it is.
    """
    first, last = source.common_range
    if timestamps:
        times = [int(t) for t in timestamps]
        if rep is not None:
            outside = [t for t in times if not source.window_inside(t, rep)]
            if outside:
                window = rep.describe_window(source.height, source.width)
                raise ValueError(
                    f"{len(outside)} of {len(times)} timestamps lie outside the recording (first: {outside[0]} us): "
                    f"a frame's {window} must lie inside [{first}, {last}] us, the time both cameras recorded"
                )
        return times
    if rate_hz is None or not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate must be a positive, finite number of frames per second, got {rate_hz}")
    count = rate_frames_until(first, last, rate_hz)
    times = [rate_frame_time(first, rate_hz, number) for number in range(1, count + 1)]
    if rep is not None:
        times = [t for t in times if source.window_inside(t, rep)]
    return times


def rate_frames_until(first_us: int, last_us: int, rate_hz: float) -> int:
    """How many frames of the ``rate_hz`` grid after ``first_us`` are due by ``last_us``: frame
    ``k = 1, 2, ...`` lies at ``first_us + k / rate_hz`` s, and is due once that is ``<= last_us``."""
    return int((last_us - first_us) // (1e6 / rate_hz))


def rate_frame_time(first_us: int, rate_hz: float, number: int) -> int:
    """The timestamp (µs, rounded) of frame ``number`` (1, 2, ...) of the ``rate_hz`` grid after ``first_us``."""
    return int(round(first_us + (1e6 / rate_hz) * number))


def check_prediction_arguments(
    rate_hz: float | None, sensor_size: tuple[int, int] | None, max_frames: int | None
) -> None:
    """Raise ValueError naming the first impossible value (before any file is read)."""
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"--rate must be a positive, finite number of frames per second, got {rate_hz}")
    if sensor_size is not None and min(sensor_size) < 1:
        raise ValueError(
            f"--sensor-size must be two positive numbers (height width), got {sensor_size[0]} {sensor_size[1]}"
        )
    if max_frames is not None and max_frames < 1:
        raise ValueError(f"--max-frames must be >= 1, got {max_frames}")


def write_frame(
    folder: Path, index: int, disparity: np.ndarray, depth: np.ndarray | None, max_disparity: int
) -> None:
    """Frame ``index``'s files in ``folder`` (see the module doc), each written atomically.

    Args:
        disparity: float32 (H, W) pixels, >= 0.
        depth: float32 (H, W) metres, or None (no depth file).
        max_disparity: the top of the colour picture's scale.
    """
    name = f"{index:06d}"
    write_disparity_png(folder / "disparity" / f"{name}.png", disparity)
    write_rgb_png(folder / "color" / f"{name}.png", disparity_to_rgb(disparity, max_disparity))
    if depth is not None:
        with atomic_output(folder / "depth" / f"{name}.npy") as tmp:
            np.save(tmp, depth)


def write_timestamps(folder: Path, timestamps: list[int]) -> None:
    """``folder/timestamps.csv``: ``# index, timestamp_us`` and a row per frame, written atomically."""
    rows = "".join(f"{index}, {timestamp}\n" for index, timestamp in enumerate(timestamps))
    atomic_write_text(folder / "timestamps.csv", "# index, timestamp_us\n" + rows)


def predict_recording(
    checkpoint: str | os.PathLike,
    left_path: str | os.PathLike,
    right_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    timestamps: list[int] | None = None,
    rate_hz: float | None = 10.0,
    rectify_maps: tuple[str, str] | None = None,
    calibration_path: str | os.PathLike | None = None,
    representation: dict | None = None,
    device: str = "cpu",
    inference: str | None = None,
    sensor_size: tuple[int, int] | None = None,
    max_frames: int | None = None,
    force: bool = False,
    onnx_model: str | os.PathLike | None = None,
    precision: str = "fp32",
    compiled: bool = False,
) -> PredictionSummary:
    """Predict disparity maps for a stereo recording and write them to ``out_dir`` (see the module doc).

    Args:
        representation: changes to the checkpoint's representation config, e.g.
            ``{"window": "time", "window_us": 50000}`` or ``{"num_events": 100000}``.
        sensor_size: (height, width) of the sensors when the files do not say it.
        max_frames: predict at most this many frames.
        force: write into a non-empty ``out_dir``, replacing what an earlier prediction wrote there.
        onnx_model: an ``.onnx`` file exported from ``checkpoint`` (``evstereo export``): the
            network runs in onnxruntime on the CPU (the checkpoint still gives the representation).
        precision: ``"fp32"`` or ``"bf16"`` (autocast; :data:`~evstereo.inference.predictor.PRECISIONS`).
        compiled: run the network through ``torch.compile`` (the first frame then takes minutes).
    """
    check_prediction_arguments(None if timestamps else rate_hz, sensor_size, max_frames)
    if onnx_model is not None and (
        device != "cpu" or inference is not None or precision != "fp32" or compiled
    ):
        raise ValueError(
            "an ONNX model runs on the CPU in float32 with the inference it was exported with: "
            "no --device, --inference, --precision or --compile"
        )
    torch_device = resolve_device(device)
    output = OutputFolder(out_dir, PREDICT_OUTPUTS, force, "evstereo predict")
    model, config, rep = load_for_prediction(
        checkpoint, torch_device, inference, representation, precision, compiled
    )
    if onnx_model is not None:
        model = OnnxDisparityModel(onnx_model)
    calibration = StereoCalibration.from_dsec_yaml(calibration_path) if calibration_path else None
    source = StereoEventSource.from_files(left_path, right_path, rectify_maps, calibration, sensor_size)
    try:
        times = frame_timestamps(source, timestamps, rate_hz, rep)[:max_frames]
        if not times:
            raise ValueError(f"no frame to predict in the shared time range {source.common_range} us")
        # Frame k's files are written in a thread while frame k + 1 is computed (PNG encoding and
        # file writes release the GIL); at most one frame waits, and a failed write raises here.
        # The writer is the innermost context: it finishes before the staging folder is moved in
        # or discarded.
        with torch.no_grad(), output as staging, ThreadPoolExecutor(1, "evstereo-writer") as writer:
            writing = None
            for index, timestamp in enumerate(times):
                batch = source.network_input(timestamp, rep, torch_device)
                disparity = frame_disparity(model, batch, f"{checkpoint}: frame {index} ({timestamp} us)")
                depth = None if calibration is None else calibration.depth_from_disparity(disparity)
                if writing is not None:
                    writing.result()
                writing = writer.submit(
                    write_frame, staging, index, disparity, depth, config.model.max_disparity
                )
            writing.result()
            write_timestamps(staging, times)
    finally:
        source.close()
    return PredictionSummary(output.target, len(times), source.rectification, calibration is not None)
