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
    OUT/pointcloud/NNNNNN.ply   3D points in metres (with a calibration and ``views.pointcloud_every``)
    OUT/timestamps.csv          "# index, timestamp_us"

and, with ``views.video``, a video of the frames beside the folder (:mod:`~evstereo.inference.views`).

``OUT`` must be empty or absent unless ``force``, which replaces those files only
(:class:`~evstereo.output_folder.OutputFolder`); nothing is written unless every frame is predicted,
and a model output that is NaN or infinite is an error, never an all-zero PNG.

With hints (``PredictorOptions.hints``: ``proxy``, a folder of per-frame files, or ``lidar``
points), a hint-trained model gets each frame's hints; hint files name the frames by timestamp
(µs) or by index in ``timestamps.csv`` (six digits), and are all checked before the first frame.

:func:`predict_recording` takes a :class:`PredictOptions`: the files, the frames and the
:class:`~evstereo.inference.predictor.PredictorOptions` of the
:class:`~evstereo.inference.predictor.Predictor` that computes each frame.
"""

from __future__ import annotations

import math
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from evstereo.config import ConfigError
from evstereo.data.config import RepresentationConfig
from evstereo.data.hint_files import HintFrame
from evstereo.data.source import StereoEventSource
from evstereo.disparity_io import write_disparity_png
from evstereo.errors import InvalidArgumentError
from evstereo.inference.camera_order import warn_if_cameras_look_swapped
from evstereo.inference.own_files import foreign_predict_files
from evstereo.inference.predictor import (
    DEFAULT_RATE_HZ,
    RECORDING,
    Prediction,
    Predictor,
    PredictorOptions,
    rate_frame_time,
    rate_frames_until,
)
from evstereo.inference.views import FrameViews, ViewOptions
from evstereo.io_utils import atomic_output, atomic_write_text
from evstereo.limits import MAX_RATE_HZ, LimitError
from evstereo.output_folder import OutputFolder
from evstereo.viz import disparity_to_rgb, write_rgb_png

#: What ``predict`` writes into its output folder (and ``force`` replaces).
PREDICT_OUTPUTS = (
    "disparity/[0-9]*.png",
    "color/[0-9]*.png",
    "depth/[0-9]*.npy",
    "pointcloud/[0-9]*.ply",
    "timestamps.csv",
)


@dataclass(frozen=True)
class PredictionSummary:
    out_dir: Path
    frames: int
    rectification: str
    depth: bool


def frame_timestamps(
    source: StereoEventSource,
    timestamps: tuple[int, ...] | list[int] | None,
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
                raise InvalidArgumentError(
                    f"{len(outside)} of {len(times)} timestamps lie outside the recording (first: {outside[0]} us): "
                    f"a frame's {window} must lie inside [{first}, {last}] us, the time both cameras recorded"
                )
        return times
    if rate_hz is None or not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InvalidArgumentError(
            f"rate must be a positive, finite number of frames per second, got {rate_hz}"
        )
    count = rate_frames_until(first, last, rate_hz)
    times = [rate_frame_time(first, rate_hz, number) for number in range(1, count + 1)]
    if rep is not None:
        times = [t for t in times if source.window_inside(t, rep)]
    return times


def no_frame_reason(source: StereoEventSource, rate_hz: float | None, rep: RepresentationConfig) -> str:
    """Why no frame of the ``rate_hz`` grid can be predicted in the time both cameras recorded:
    the rate's period is longer than that time, or no frame's window fits inside it."""
    first, last = source.common_range
    span_ms = (last - first) / 1e3
    prefix = f"no frame to predict in the shared time range [{first}, {last}] us ({span_ms:.1f} ms both cameras recorded)"
    if rate_hz is None:
        return prefix
    period_ms = 1e3 / rate_hz
    count = rate_frames_until(first, last, rate_hz)
    if count == 0:
        wanted = 1e6 / max(last - first, 1)
        return (
            f"{prefix}: at --rate {rate_hz:g} Hz the first frame comes {period_ms:.1f} ms after the first "
            f"shared event, past the end; give --rate above {wanted:.3g} Hz, or --timestamps"
        )
    window = rep.describe_window(source.height, source.width)
    return (
        f"{prefix}: none of the {count} frame(s) at --rate {rate_hz:g} Hz has its {window} inside "
        "that range (the window is longer than the recording); give a shorter window "
        "(--window-us or --num-events)"
    )


def check_rate_and_frames(rate_hz: float | None, max_frames: int | None) -> None:
    """Raise ConfigError naming the first impossible value (before any file is read); ``rate_hz``
    None: frames at given timestamps."""
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ConfigError(f"--rate must be a positive, finite number of frames per second, got {rate_hz}")
    if rate_hz is not None and rate_hz > MAX_RATE_HZ:
        raise LimitError(
            f"--rate must be at most {MAX_RATE_HZ:g} frames per second (one per microsecond), got {rate_hz:g}"
        )
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"--max-frames must be >= 1, got {max_frames}")


@dataclass(frozen=True)
class PredictOptions:
    """What :func:`predict_recording` does.

    Attributes:
        predictor: the model and how it runs (:class:`~evstereo.inference.predictor.PredictorOptions`).
        left, right: the two cameras' event files, of one kind.
        out_dir: the output folder.
        timestamps: predict at these times (µs); default: at ``rate_hz``.
        rate_hz: frames per second over the recording, when no timestamps are given.
        max_frames: predict at most this many frames.
        force: write into a non-empty ``out_dir``, replacing what an earlier prediction wrote there.
        progress: say how many frames are coming, over which time, and show a progress bar
            (on standard error).
        views: the video and point clouds to write besides the maps (none by default).

    Raises:
        ConfigError: a rate that is not positive and finite (without timestamps), or ``max_frames < 1``.
    """

    predictor: PredictorOptions
    left: str | os.PathLike
    right: str | os.PathLike
    out_dir: str | os.PathLike
    timestamps: tuple[int, ...] | None = None
    rate_hz: float = DEFAULT_RATE_HZ
    max_frames: int | None = None
    force: bool = False
    progress: bool = False
    views: ViewOptions = ViewOptions()

    def __post_init__(self) -> None:
        if self.timestamps is not None:
            object.__setattr__(self, "timestamps", tuple(self.timestamps))
        check_rate_and_frames(None if self.timestamps else self.rate_hz, self.max_frames)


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


def write_frame_and_views(
    folder: Path, index: int, prediction: Prediction, max_disparity: int, views: FrameViews
) -> None:
    """Frame ``index``'s files (:func:`write_frame`) and its video picture and point cloud."""
    write_frame(folder, index, prediction.disparity, prediction.depth, max_disparity)
    views.add(
        folder,
        index,
        prediction.timestamp_us,
        prediction.disparity,
        prediction.depth,
        prediction.left_polarity,
    )


def write_timestamps(folder: Path, timestamps: list[int]) -> None:
    """``folder/timestamps.csv``: ``# index, timestamp_us`` and a row per frame, written atomically."""
    rows = "".join(f"{index}, {timestamp}\n" for index, timestamp in enumerate(timestamps))
    atomic_write_text(folder / "timestamps.csv", "# index, timestamp_us\n" + rows)


def predict_recording(options: PredictOptions) -> PredictionSummary:
    """Predict disparity maps for a stereo recording and write them to ``options.out_dir`` (see the module doc)."""
    output = OutputFolder(
        options.out_dir, PREDICT_OUTPUTS, options.force, "evstereo predict", judge=foreign_predict_files
    )
    options.views.check(options.predictor.calibration, options.out_dir)
    predictor = Predictor(options.predictor)
    source = predictor.open_recording(options.left, options.right)
    try:
        times = frame_timestamps(source, options.timestamps, options.rate_hz, predictor.representation)
        times = times[: options.max_frames]
        if not times:
            raise InvalidArgumentError(no_frame_reason(source, options.rate_hz, predictor.representation))
        warn_if_cameras_look_swapped(source, times, predictor.representation)
        predictor.open_hints([HintFrame(RECORDING, t, i) for i, t in enumerate(times)])
        # Frame k's files are written in a thread while frame k + 1 is computed (PNG encoding and
        # file writes release the GIL); at most one frame waits, and a failed write raises here.
        # The writer is the innermost context: it finishes before the staging folder is moved in
        # or discarded.
        if options.progress:
            span_s = (times[-1] - times[0]) / 1e6
            print(f"predicting {len(times)} frames over {span_s:.3f} s of the recording", file=sys.stderr)
        bar = tqdm(total=len(times), desc="predict", unit="frame", disable=not options.progress)
        views = FrameViews(
            options.views,
            predictor.calibration,
            predictor.max_disparity,
            None if options.timestamps else options.rate_hz,
        )
        with (
            torch.no_grad(),
            output as staging,
            views,
            ThreadPoolExecutor(1, "evstereo-writer") as writer,
            bar,
        ):
            writing = None
            for index, timestamp in enumerate(times):
                frame = f"{options.predictor.checkpoint}: frame {index} ({timestamp} us)"
                prediction = predictor.predict(source, timestamp, frame, index)
                if writing is not None:
                    writing.result()
                writing = writer.submit(
                    write_frame_and_views, staging, index, prediction, predictor.max_disparity, views
                )
                bar.update()
            writing.result()
            write_timestamps(staging, times)
    finally:
        source.close()
    return PredictionSummary(output.target, len(times), source.rectification, predictor.gives_depth)
