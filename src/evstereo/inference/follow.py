"""``predict --follow``: frames from two EVT 2.0 ``.raw`` files while the cameras still write them.

Both files are read as they grow (:class:`~evstereo.events.Evt2Follower`) and their new events
pushed into a :class:`~evstereo.inference.stream.StereoStream`; each frame is written into the output folder
as soon as the stream makes it, in ``predict``'s layout (``disparity/``, ``color/``, ``depth/``,
``timestamps.csv`` rewritten after each frame), every file atomically. Following stops when
neither file has grown for ``idle_s`` seconds, or after ``max_frames`` frames; the frames are then
those ``predict`` writes for the finished files. The video and point clouds of ``views`` are
written as in ``predict`` (:mod:`~evstereo.inference.views`); the video appears when following stops.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

from evstereo.config import ConfigError
from evstereo.data.layout import CAMERAS
from evstereo.errors import InvalidArgumentError
from evstereo.events import EventsError, Evt2Follower
from evstereo.inference.predict import (
    PredictionSummary,
    check_rate_and_frames,
    write_frame,
    write_timestamps,
)
from evstereo.inference.predictor import DEFAULT_RATE_HZ, Predictor, PredictorOptions, Rectification
from evstereo.inference.stream import StereoStream
from evstereo.inference.views import FrameViews, ViewOptions
from evstereo.io_utils import check_output_path, remove_if_empty
from evstereo.output_folder import OutputFolderError


@dataclass(frozen=True)
class FollowOptions:
    """What :func:`follow_recording` does.

    Attributes:
        predictor: the model and how it runs (:class:`~evstereo.inference.predictor.PredictorOptions`).
        left, right: the two cameras' growing EVT 2.0 ``.raw`` files.
        out_dir: the output folder (empty or absent).
        rate_hz: frames per second.
        max_frames: stop after this many frames.
        idle_s: stop once neither file has grown for this many seconds.
        poll_s: how long to wait before looking at the files again when they did not grow.
        views: the video and point clouds to write besides the maps (none by default).

    Raises:
        ConfigError: a rate or an idle time that is not positive and finite, or ``max_frames < 1``.
    """

    predictor: PredictorOptions
    left: str | os.PathLike
    right: str | os.PathLike
    out_dir: str | os.PathLike
    rate_hz: float = DEFAULT_RATE_HZ
    max_frames: int | None = None
    idle_s: float = 5.0
    poll_s: float = 0.05
    views: ViewOptions = ViewOptions()

    def __post_init__(self) -> None:
        check_rate_and_frames(self.rate_hz, self.max_frames)
        if not (math.isfinite(self.idle_s) and self.idle_s > 0):
            raise ConfigError(f"--follow-idle must be a positive number of seconds, got {self.idle_s}")


def follow_recording(options: FollowOptions) -> PredictionSummary:
    """Follow two growing ``.raw`` files and write each frame as it comes (see the module doc).

    Raises:
        ValueError: files that are not ``.raw``, sensors of different sizes, or a packet the stream
            refuses (naming the camera).
        OutputFolderError: ``out_dir`` holds files (frames are written into it as they come, so it
            must be empty or absent).
    """
    paths = (Path(options.left), Path(options.right))
    for path in paths:
        if path.suffix.lower() != ".raw":
            raise InvalidArgumentError(
                f"--follow reads Prophesee EVT 2.0 .raw files as they grow; got {path}"
            )
    target = check_output_path(options.out_dir, "folder").absolute()
    if target.is_dir() and any(target.iterdir()):
        raise OutputFolderError(
            f"output folder {target} is not empty: --follow writes frames into it as they come, "
            "so it must be empty or absent"
        )
    hints = options.predictor.hints
    if options.predictor.lidar is not None or (hints is not None and os.fspath(hints) != "proxy"):
        raise ConfigError(
            "--follow takes --hints proxy only: hint files and LiDAR scans name frames known in advance "
            "(predict the finished recording with them instead)"
        )
    options.views.check(options.predictor.calibration, target)
    predictor = Predictor(options.predictor)
    rectification = predictor.rectification(paths)
    size = rectification.sensor_size or (None, None)
    followers = dict(zip(CAMERAS, (Evt2Follower(path, *size) for path in paths)))
    left, right = followers["left"], followers["right"]
    if (left.height, left.width) != (right.height, right.width):
        raise EventsError(f"left sensor is {left.height}x{left.width}, right is {right.height}x{right.width}")
    sensors = Rectification(rectification.maps, rectification.description, (left.height, left.width))
    stream = StereoStream.from_predictor(predictor, rate_hz=options.rate_hz, rectification=sensors)
    target.mkdir(parents=True, exist_ok=True)
    timestamps: list[int] = []
    views = FrameViews(options.views, predictor.calibration, predictor.max_disparity, options.rate_hz)
    try:
        with views:
            _follow(options, followers, stream, predictor, views, target, timestamps)
    except Exception:
        if not timestamps:
            remove_if_empty(target)
        raise
    return PredictionSummary(target, len(timestamps), rectification.description, predictor.gives_depth)


def _follow(options, followers, stream, predictor, views, target, timestamps) -> None:
    """Push the files' new events into ``stream`` and write each frame it makes, until the files stop
    growing or ``options.max_frames`` are made (appending their times to ``timestamps``)."""
    last_growth = time.monotonic()
    while options.max_frames is None or len(timestamps) < options.max_frames:
        grew = False
        for camera, follower in followers.items():
            events = follower.read_new()
            grew = grew or len(events) > 0
            for frame in stream.push(camera, events):
                if len(timestamps) == options.max_frames:
                    break
                write_frame(target, frame.index, frame.disparity, frame.depth, predictor.max_disparity)
                views.add(
                    target, frame.index, frame.timestamp_us, frame.disparity, frame.depth, frame.left_polarity
                )
                timestamps.append(frame.timestamp_us)
                write_timestamps(target, timestamps)
        if grew:
            last_growth = time.monotonic()
        elif time.monotonic() - last_growth >= options.idle_s:
            break
        else:
            time.sleep(options.poll_s)
    if not timestamps:
        raise EventsError(
            f"{options.left}, {options.right}: no frame was made: the files never held a whole window both "
            f"cameras recorded before they stopped growing for {options.idle_s:g} s"
        )
