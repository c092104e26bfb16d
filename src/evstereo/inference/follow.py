"""``predict --follow``: frames from two EVT 2.0 ``.raw`` files while the cameras still write them.

Both files are read as they grow (:class:`~evstereo.events.Evt2Follower`) and their new events
pushed into a :class:`~evstereo.inference.stream.StereoStream`; each frame is written into the output folder
as soon as the stream makes it, in ``predict``'s layout (``disparity/``, ``color/``, ``depth/``,
``timestamps.csv`` rewritten after each frame), every file atomically. Following stops when
neither file has grown for ``idle_s`` seconds, or after ``max_frames`` frames; the frames are then
those ``predict`` writes for the finished files.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

from evstereo.calibration import StereoCalibration
from evstereo.data.representation import CAMERAS
from evstereo.data.source import choose_rectification
from evstereo.events import EventsError, Evt2Follower
from evstereo.experiment.device import resolve_device
from evstereo.inference.predict import (
    PredictionSummary,
    check_prediction_arguments,
    write_frame,
    write_timestamps,
)
from evstereo.inference.predictor import load_for_prediction
from evstereo.inference.stream import StereoStream
from evstereo.io_utils import check_output_path, remove_if_empty
from evstereo.output_folder import OutputFolderError


def follow_recording(
    checkpoint: str | os.PathLike,
    left_path: str | os.PathLike,
    right_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    rate_hz: float = 10.0,
    rectify_maps: tuple[str, str] | None = None,
    calibration_path: str | os.PathLike | None = None,
    representation: dict | None = None,
    device: str = "cpu",
    inference: str | None = None,
    sensor_size: tuple[int, int] | None = None,
    max_frames: int | None = None,
    idle_s: float = 5.0,
    poll_s: float = 0.05,
    precision: str = "fp32",
    compiled: bool = False,
) -> PredictionSummary:
    """Follow two growing ``.raw`` files and write each frame as it comes (see the module doc).

    Args are those of :func:`~evstereo.inference.predict.predict_recording`, plus:
        idle_s: stop once neither file has grown for this many seconds.
        poll_s: how long to wait before looking at the files again when they did not grow.

    Raises:
        ValueError: files that are not ``.raw``, impossible arguments, sensors of different sizes,
            or a packet the stream refuses (naming the camera).
        OutputFolderError: ``out_dir`` holds files (frames are written into it as they come, so it
            must be empty or absent).
    """
    check_prediction_arguments(rate_hz, sensor_size, max_frames)
    if not (math.isfinite(idle_s) and idle_s > 0):
        raise ValueError(f"--follow-idle must be a positive number of seconds, got {idle_s}")
    paths = (Path(left_path), Path(right_path))
    for path in paths:
        if path.suffix.lower() != ".raw":
            raise ValueError(f"--follow reads Prophesee EVT 2.0 .raw files as they grow; got {path}")
    target = check_output_path(out_dir, "folder").absolute()
    if target.is_dir() and any(target.iterdir()):
        raise OutputFolderError(
            f"output folder {target} is not empty: --follow writes frames into it as they come, "
            "so it must be empty or absent"
        )
    torch_device = resolve_device(device)
    model, config, rep = load_for_prediction(
        checkpoint, torch_device, inference, representation, precision, compiled
    )
    calibration = StereoCalibration.from_dsec_yaml(calibration_path) if calibration_path else None
    maps, how = choose_rectification(paths, rectify_maps, calibration)
    if sensor_size is None and maps is not None:
        sensor_size = maps[0].shape[:2]
    followers = dict(zip(CAMERAS, (Evt2Follower(path, *(sensor_size or (None, None))) for path in paths)))
    left, right = followers["left"], followers["right"]
    if (left.height, left.width) != (right.height, right.width):
        raise ValueError(f"left sensor is {left.height}x{left.width}, right is {right.height}x{right.width}")
    stream = StereoStream(
        model,
        rep,
        rate_hz=rate_hz,
        sensor_size=(left.height, left.width),
        rectify_maps=maps,
        calibration=calibration,
        device=torch_device,
    )
    target.mkdir(parents=True, exist_ok=True)
    timestamps: list[int] = []
    last_growth = time.monotonic()
    while max_frames is None or len(timestamps) < max_frames:
        grew = False
        for camera, follower in followers.items():
            events = follower.read_new()
            grew = grew or len(events) > 0
            for frame in stream.push(camera, events):
                if len(timestamps) == max_frames:
                    break
                write_frame(target, frame.index, frame.disparity, frame.depth, config.model.max_disparity)
                timestamps.append(frame.timestamp_us)
                write_timestamps(target, timestamps)
        if grew:
            last_growth = time.monotonic()
        elif time.monotonic() - last_growth >= idle_s:
            break
        else:
            time.sleep(poll_s)
    if not timestamps:
        remove_if_empty(target)
        raise EventsError(
            f"{paths[0]}, {paths[1]}: no frame was made: the files never held a whole window both cameras "
            f"recorded before they stopped growing for {idle_s:g} s"
        )
    return PredictionSummary(target, len(timestamps), how, calibration is not None)
