"""``predict``: disparity (and depth) maps from a trained model on your own stereo event recordings.

Inputs are one left and one right event file of the same kind: DSEC ``events.h5`` (read lazily),
Prophesee EVT 2.0 ``.raw`` or ``.npz`` (read whole). Rectification, in this order of preference:
``rectify_maps`` given; a ``rectify_map.h5`` beside each DSEC ``events.h5``; maps computed from
the ``calibration`` (a DSEC ``cam_to_cam.yaml``); otherwise the events are taken as rectified.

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

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from evstereo.calibration import StereoCalibration
from evstereo.data.config import RepresentationConfig
from evstereo.data.rectification import RectifyLookup
from evstereo.data.representation import camera_representation, decode_mes
from evstereo.data.windows import InMemoryEventSource, common_time_range, stereo_windows
from evstereo.disparity_io import write_disparity_png
from evstereo.engine.distributed import resolve_device
from evstereo.engine.loading import load_trained_model
from evstereo.events import (
    DsecEventReader,
    identity_rectify_map,
    load_rectify_map,
    read_events,
    rectify_map_from_calibration,
)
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


def open_source(path: Path, height: int | None, width: int | None):
    """A lazy reader for DSEC ``.h5`` (480 x 640 unless told); the whole file in memory for ``.raw`` / ``.npz``."""
    if path.suffix.lower() in (".h5", ".hdf5"):
        return DsecEventReader(path, height or 480, width or 640)
    return InMemoryEventSource(read_events(path, height, width), str(path))


def _beside_maps(paths: tuple[Path, Path]) -> tuple[Path, Path] | None:
    beside = tuple(p.parent / "rectify_map.h5" for p in paths)
    if all(p.suffix.lower() in (".h5", ".hdf5") and b.is_file() for p, b in zip(paths, beside)):
        return beside
    return None


def choose_rectification(
    paths: tuple[Path, Path],
    rectify_maps: tuple[Path, Path] | None,
    calibration: StereoCalibration | None,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """The two rectify maps to use (None: events taken as rectified) and where they came from."""
    if rectify_maps is not None:
        return (load_rectify_map(rectify_maps[0]), load_rectify_map(rectify_maps[1])), "given rectify maps"
    beside = _beside_maps(paths)
    if beside is not None:
        return (
            load_rectify_map(beside[0]),
            load_rectify_map(beside[1]),
        ), "rectify_map.h5 beside each events.h5"
    if calibration is not None:
        maps = (
            rectify_map_from_calibration(calibration.left),
            rectify_map_from_calibration(calibration.right),
        )
        return maps, f"maps computed from {calibration.source}"
    return None, "none (events taken as rectified)"


def window_inside(timestamp_us: int, rep: RepresentationConfig, common_range: tuple[int, int]) -> bool:
    """Whether the window of a frame at ``timestamp_us`` lies inside ``common_range`` (first, last µs).

    A time window ``[t - window_us, t)`` must start at or after the first shared event; a count
    window (the newest events before ``t``) needs a shared event before ``t``. Either must end by
    the last shared event (``t <= last + 1``): later frames would show stale events.
    """
    first, last = common_range
    start = timestamp_us - rep.window_us if rep.window == "time" else timestamp_us - 1
    return first <= start and timestamp_us <= last + 1


def frame_timestamps(
    common_range: tuple[int, int],
    timestamps: list[int] | None,
    rate_hz: float | None,
    rep: RepresentationConfig | None = None,
) -> list[int]:
    """The given timestamps, or every 1/rate s after the first shared event up to the last.

    With ``rep``, given timestamps whose window is not inside ``common_range`` are refused
    (:func:`window_inside`) and rate-spaced ones are kept only where it is.
    """
    first, last = common_range
    if timestamps:
        times = [int(t) for t in timestamps]
        if rep is not None:
            outside = [t for t in times if not window_inside(t, rep, common_range)]
            if outside:
                window = f"{rep.window_us} us" if rep.window == "time" else f"{rep.num_events}-event"
                raise ValueError(
                    f"{len(outside)} of {len(times)} timestamps lie outside the recording (first: {outside[0]} us): "
                    f"a frame's {window} window must lie inside [{first}, {last}] us, the time both cameras recorded"
                )
        return times
    if rate_hz is None or not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate must be a positive, finite number of frames per second, got {rate_hz}")
    step = 1e6 / rate_hz
    count = int((last - first) // step)
    times = [int(round(first + step * (i + 1))) for i in range(count)]
    if rep is not None:
        times = [t for t in times if window_inside(t, rep, common_range)]
    return times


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


def check_finite_disparity(disparity: np.ndarray, checkpoint, index: int, timestamp_us: int) -> None:
    """Raise ValueError when the model's disparity (H, W) holds NaN or infinite values."""
    bad = int(np.count_nonzero(~np.isfinite(disparity)))
    if bad:
        raise ValueError(
            f"{checkpoint}: the model's disparity is NaN or infinite at {bad} of {disparity.size} pixels of "
            f"frame {index} ({timestamp_us} us); nothing written (damaged weights or a diverged training?)"
        )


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
) -> PredictionSummary:
    """Predict disparity maps for a stereo recording and write them to ``out_dir`` (see the module doc).

    Args:
        representation: changes to the checkpoint's representation config, e.g.
            ``{"window": "time", "window_us": 50000}`` or ``{"num_events": 100000}``.
        sensor_size: (height, width) of the sensors when the files do not say it.
        max_frames: predict at most this many frames.
        force: write into a non-empty ``out_dir``, replacing what an earlier prediction wrote there.
    """
    check_prediction_arguments(None if timestamps else rate_hz, sensor_size, max_frames)
    paths = (Path(left_path), Path(right_path))
    if paths[0].suffix.lower() != paths[1].suffix.lower():
        raise ValueError(f"left and right files are of different kinds: {paths[0].name}, {paths[1].name}")
    torch_device = resolve_device(device)
    output = OutputFolder(out_dir, PREDICT_OUTPUTS, force, "evstereo predict")
    model, config, _ = load_trained_model(checkpoint, torch_device, inference)
    rep = dataclasses.replace(config.data.representation, **(representation or {}))
    if rep.num_channels != config.model.num_channels:
        raise ValueError(f"the model takes {config.model.num_channels} MES channels, not {rep.num_channels}")
    calibration = StereoCalibration.from_dsec_yaml(calibration_path) if calibration_path else None
    maps, how = choose_rectification(
        paths, tuple(map(Path, rectify_maps)) if rectify_maps else None, calibration
    )
    if sensor_size is None and maps is not None:
        sensor_size = maps[0].shape[:2]
    height, width = sensor_size if sensor_size is not None else (None, None)
    sources = tuple(open_source(p, height, width) for p in paths)
    if (sources[0].height, sources[0].width) != (sources[1].height, sources[1].width):
        raise ValueError(
            f"left sensor is {sources[0].height}x{sources[0].width}, right is {sources[1].height}x{sources[1].width}"
        )
    if maps is None:
        maps = tuple(identity_rectify_map(s.height, s.width) for s in sources)
    lookups = tuple(RectifyLookup(m) for m in maps)
    for lookup, source, path in zip(lookups, sources, paths):
        if (lookup.raw_height, lookup.raw_width) != (source.height, source.width):
            raise ValueError(
                f"{path}: sensor is {source.height}x{source.width}, its rectify map {lookup.raw_height}x{lookup.raw_width}"
            )
    common = common_time_range(*sources)
    times = frame_timestamps(common, timestamps, rate_hz, rep)
    if max_frames is not None:
        times = times[:max_frames]
    if not times:
        raise ValueError(f"no frame to predict in the shared time range {common} us")
    out_h, out_w = lookups[0].height, lookups[0].width
    rows = []
    with torch.no_grad(), output as staging:
        for index, timestamp in enumerate(times):
            left, right = stereo_windows(*sources, timestamp, rep, common)
            left, right = lookups[0].apply(left), lookups[1].apply(right)
            batch = _network_input(left, right, out_h, out_w, rep, torch_device)
            disparity = model(batch)["disparity"][0, 0].float().cpu().numpy()
            check_finite_disparity(disparity, checkpoint, index, timestamp)
            disparity = np.maximum(disparity, 0.0)
            name = f"{index:06d}"
            write_disparity_png(staging / "disparity" / f"{name}.png", disparity)
            write_rgb_png(
                staging / "color" / f"{name}.png", disparity_to_rgb(disparity, config.model.max_disparity)
            )
            if calibration is not None:
                with atomic_output(staging / "depth" / f"{name}.npy") as tmp:
                    np.save(tmp, calibration.depth_from_disparity(disparity))
            rows.append(f"{index}, {timestamp}")
        atomic_write_text(staging / "timestamps.csv", "# index, timestamp_us\n" + "\n".join(rows) + "\n")
    return PredictionSummary(output.target, len(times), how, calibration is not None)


def _network_input(left, right, height: int, width: int, rep: RepresentationConfig, device) -> dict:
    batch = {}
    for side, events in (("left", left), ("right", right)):
        code, motion = camera_representation(events, height, width, rep)
        batch[f"{side}_mes"] = torch.from_numpy(decode_mes(code, rep.num_channels))[None].to(device)
        batch[f"{side}_motion"] = torch.from_numpy(motion)[None, None].to(device)
    return batch
