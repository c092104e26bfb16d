"""Event recordings without ground truth: the stereo sources of a root's sequences and frame times
at a rate over the span both cameras recorded.

``evstereo adapt`` reads a user's own rig through this module and nothing else, so it never opens a
ground-truth file: the root's benchmark (:mod:`evstereo.data.datasets`) opens only a sequence's
events and rectification (on DSEC ``events/{left,right}/events.h5`` and ``rectify_map.h5``; its
``disparity/`` folder, when there is one, is never looked at), and frame times come from a rate
instead of the ground truth's timestamps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.datasets import resolve_benchmark
from evstereo.data.dsec import open_unlabelled_sequence
from evstereo.data.errors import DatasetError
from evstereo.data.source import StereoEventSource
from evstereo.errors import InvalidArgumentError

__all__ = [
    "MAX_RATE_HZ",
    "UnlabelledRecording",
    "open_unlabelled_sequence",
    "rate_timestamps",
    "unlabelled_pair",
    "unlabelled_split",
]

#: Frame rates above this are refused (a frame every 1 ms already repeats most events).
MAX_RATE_HZ = 1000.0


@dataclass
class UnlabelledRecording:
    """One stereo recording without ground truth and the frame times chosen on it.

    Attributes:
        name: the sequence name (or the recording's files, in words).
        source: its two cameras' rectified events.
        timestamps: frame times, µs, increasing, each window inside ``source.common_range``.
    """

    name: str
    source: StereoEventSource
    timestamps: list[int] = field(default_factory=list)


def rate_timestamps(
    source: StereoEventSource, rate_hz: float, representation: RepresentationConfig
) -> list[int]:
    """Frame times every ``1 / rate_hz`` s from the first event both cameras recorded to the last,
    keeping those whose window lies inside the shared span (:meth:`StereoEventSource.window_inside`).

    Raises:
        ValueError: a rate that is not a positive number up to :data:`MAX_RATE_HZ`.
    """
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= MAX_RATE_HZ):
        raise InvalidArgumentError(f"rate must be in (0, {MAX_RATE_HZ:g}] frames per second, got {rate_hz}")
    first, last = source.common_range
    step = 1e6 / rate_hz
    times = [round(first + step * k) for k in range(1, int((last + 1 - first) / step) + 1)]
    return [t for t in times if source.window_inside(t, representation)]


def unlabelled_split(
    config: DataConfig, split: str, rate_hz: float, representation: RepresentationConfig | None = None
) -> list[UnlabelledRecording]:
    """Every sequence of ``split`` under ``config.root`` (restricted to ``config.sequences``), with
    frame times at ``rate_hz``; the windows are ``representation``'s (default ``config``'s).

    Raises:
        DatasetError: no such root, split or sequence (the benchmark's ``split_sequence_names``),
            a sequence's events unreadable, or no frame whose window lies in the time both cameras
            recorded, naming the root.
    """
    representation = representation or config.representation
    benchmark = resolve_benchmark(config)
    root, split_dir, names = benchmark.split_sequence_names(config, split)
    recordings = []
    for name in names:
        source = benchmark.open_recording(root, split_dir, name)
        recordings.append(UnlabelledRecording(name, source, rate_timestamps(source, rate_hz, representation)))
    if not any(r.timestamps for r in recordings):
        raise DatasetError(
            f"split {split!r} of {root}: no frame at {rate_hz:g} Hz has its "
            f"{representation.describe_window()} inside the time both cameras recorded"
        )
    return recordings


def unlabelled_pair(
    source: StereoEventSource, name: str, rate_hz: float, representation: RepresentationConfig
) -> UnlabelledRecording:
    """One recording from an opened pair of event files, with frame times at ``rate_hz``.

    Raises:
        DatasetError: no frame whose window lies in the time both cameras recorded.
    """
    timestamps = rate_timestamps(source, rate_hz, representation)
    if not timestamps:
        raise DatasetError(
            f"{name}: no frame at {rate_hz:g} Hz has its {representation.describe_window(source.height, source.width)} "
            f"inside the time both cameras recorded {list(source.common_range)} us"
        )
    return UnlabelledRecording(name, source, timestamps)
