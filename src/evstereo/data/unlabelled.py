"""Event recordings without ground truth: the stereo sources of a DSEC-layout root's sequences and
frame times at a rate over the span both cameras recorded.

``evstereo adapt`` reads a user's own rig through this module and nothing else, so it never opens a
ground-truth file: a sequence needs only ``events/{left,right}/events.h5`` and ``rectify_map.h5``
(the DSEC layout, :mod:`evstereo.data.sequence`); its ``disparity/`` folder, when there is one, is
never looked at, and frame times come from a rate instead of ``disparity/timestamps.txt``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from evstereo.data import layout
from evstereo.data.catalog import split_sequence_names
from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.errors import DatasetError
from evstereo.data.rectification import RectifyLookup
from evstereo.data.source import StereoEventSource
from evstereo.errors import InvalidArgumentError
from evstereo.events import DsecEventReader, EventFileError, load_rectify_map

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


def open_unlabelled_sequence(root: Path, split_dir: str, name: str) -> StereoEventSource:
    """The stereo source of ``root/split_dir/name`` from its event files and rectify maps only.

    Raises:
        DatasetError: naming the file that is missing or unreadable, or the two cameras not
            overlapping in time.
    """
    sequence = layout.sequence_path(root, split_dir, name)
    readers, lookups = [], []
    for camera in layout.CAMERAS:
        events_path = layout.events_path(sequence, camera)
        map_path = layout.rectify_map_path(sequence, camera)
        for path in (events_path, map_path):
            if not path.is_file():
                raise DatasetError(f"{path}: file not found (sequence {name!r})")
        try:
            rectify_map = load_rectify_map(map_path)
            reader = DsecEventReader(events_path, *rectify_map.shape[:2])
            empty = len(reader) == 0
        except (OSError, KeyError, ValueError, EventFileError) as exc:
            raise DatasetError(f"{events_path}: not readable as DSEC events ({exc})") from exc
        if empty:
            raise DatasetError(f"{events_path}: the file holds no events (sequence {name!r})")
        readers.append(reader)
        lookups.append(RectifyLookup(rectify_map))
    try:
        return StereoEventSource(
            *readers, *lookups, rectification=f"{layout.RECTIFY_MAP_FILE} of each camera"
        )
    except ValueError as exc:
        raise DatasetError(f"sequence {name!r} of {root}: {exc}") from exc


def unlabelled_split(
    config: DataConfig, split: str, rate_hz: float, representation: RepresentationConfig | None = None
) -> list[UnlabelledRecording]:
    """Every sequence of ``split`` under ``config.root`` (restricted to ``config.sequences``), with
    frame times at ``rate_hz``; the windows are ``representation``'s (default ``config``'s).

    Raises:
        DatasetError: no such root, split or sequence (:func:`~evstereo.data.catalog.split_sequence_names`),
            a sequence's events unreadable, or no frame whose window lies in the time both cameras
            recorded, naming the root.
    """
    representation = representation or config.representation
    root, split_dir, names = split_sequence_names(config, split)
    recordings = []
    for name in names:
        source = open_unlabelled_sequence(root, split_dir, name)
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
