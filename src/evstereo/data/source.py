"""``StereoEventSource``: the one way from two cameras' events to the network's input.

A stereo source is two :class:`~evstereo.events.EventSource` objects (left and right camera), the
rectification of each (:class:`~evstereo.data.rectification.RectifyLookup`) and the time range both
cameras recorded. For a timestamp and a :class:`~evstereo.data.config.RepresentationConfig` it gives
the rectified event windows (:meth:`~StereoEventSource.windows`), their compact representation
(:meth:`~StereoEventSource.representation`, what the data set augments and the cache stores) and the
model's input batch (:meth:`~StereoEventSource.network_input`). The data set's sequences
(:class:`~evstereo.data.sequence.DsecSequence`), ``predict`` and the demo's baselines all read
events through it, so they see the same windows.

Building one reads the two time ranges and nothing else (the rectification tables are built by
the caller, once per camera). A source whose events grow (:class:`~evstereo.inference.stream.StereoStream`,
which appends packets to an :class:`~evstereo.events.InMemoryEventSource` per camera) builds a new
``StereoEventSource`` over the same buffers and lookups when it wants the grown time range, giving
the time both cameras recorded since its buffers drop their oldest events; the windows and the
network input are then computed exactly as for a recording.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import torch

from evstereo.calibration import CalibrationError, StereoCalibration
from evstereo.data.config import RepresentationConfig
from evstereo.data.layout import CAMERAS, EVENTS_FILE, RECTIFY_MAP_FILE, rectify_map_beside
from evstereo.data.rectification import RectifyLookup
from evstereo.data.representation import FrameRepresentation, camera_representation
from evstereo.events import (
    Events,
    EventsError,
    EventSource,
    common_time_range,
    identity_rectify_map,
    load_rectify_map,
    mes_and_motion,
    open_event_source,
    rectified_points,
    rectify_map_from_calibration,
)
from evstereo.events.dsec_h5 import check_regular_file
from evstereo.limits import check_image_size

AS_RECTIFIED = "none (events taken as rectified)"
#: A window whose events fall outside the image by more than this fraction is refused, not used.
MAX_OUTSIDE_FRACTION = 0.5
#: ... when it holds at least this many events (a few stray events say nothing).
MIN_EVENTS_TO_JUDGE = 100
#: Events of a lazily read file whose drops (outside the sensor size) are counted when it is opened.
SENSOR_SAMPLE_EVENTS = 4096
#: Rectify maps are compared with the calibration's at every this many pixels in both directions ...
MAP_CHECK_STEP = 16
#: ... and fit it when their median distance is at most this (pixels).
MAP_CALIBRATION_TOLERANCE_PX = 1.0
#: The network input's keys, in the order :func:`~evstereo.data.representation.network_tensors` gives them.
NETWORK_INPUTS = ("left_mes", "right_mes", "left_motion", "right_motion")


class MapCalibrationWarning(UserWarning):
    """Rectify maps that do not fit the calibration given beside them."""


class SameFileWarning(UserWarning):
    """One file given as both cameras' events (allowed, but never a real stereo pair)."""


class StereoEventSource:
    """Two cameras' events, rectified, over the time both recorded.

    Args:
        left, right: the cameras' raw (unrectified) events; both of one sensor size.
        left_lookup, right_lookup: their rectification (raw sensor size -> one rectified size);
            ``None``: the events are taken as rectified.
        rectification: where the rectification came from, in words (for reports).
        common_range: (first, last) µs, the time both cameras recorded, for sources that no
            longer hold their first events (a stream's buffers); default: from the sources.

    Attributes:
        sources, lookups: ``{"left": ..., "right": ...}``: the event sources and rectifications.
        height, width: the rectified image size (H x W), the size of every representation.
        common_range: (first, last) µs, the time both cameras recorded.
        rectification: as given.

    Raises:
        EventsError: sensors of different sizes, a rectification that does not fit its sensor, a
            source without events, or sources that do not overlap in time (naming the source).
    """

    def __init__(
        self,
        left: EventSource,
        right: EventSource,
        left_lookup: RectifyLookup | None = None,
        right_lookup: RectifyLookup | None = None,
        rectification: str = AS_RECTIFIED,
        common_range: tuple[int, int] | None = None,
    ):
        if (left.height, left.width) != (right.height, right.width):
            raise EventsError(
                f"left sensor is {left.height}x{left.width}, right is {right.height}x{right.width}"
            )
        self.sources = {"left": left, "right": right}
        given = {"left": left_lookup, "right": right_lookup}
        self.lookups = {
            camera: lookup
            if lookup is not None
            else RectifyLookup(identity_rectify_map(self.sources[camera].height, self.sources[camera].width))
            for camera, lookup in given.items()
        }
        for camera in CAMERAS:
            source, lookup = self.sources[camera], self.lookups[camera]
            if (lookup.raw_height, lookup.raw_width) != (source.height, source.width):
                raise EventsError(
                    f"{source.name}: sensor is {source.height}x{source.width}, its rectify map "
                    f"{lookup.raw_height}x{lookup.raw_width}"
                )
        sizes = {camera: (lookup.height, lookup.width) for camera, lookup in self.lookups.items()}
        if sizes["left"] != sizes["right"]:
            raise EventsError(
                f"the rectified images differ in size: left {sizes['left'][0]}x{sizes['left'][1]}, "
                f"right {sizes['right'][0]}x{sizes['right'][1]}"
            )
        self.height, self.width = sizes["left"]
        self.rectification = rectification
        self.common_range = common_time_range(left, right) if common_range is None else common_range

    @classmethod
    def from_files(
        cls,
        left_path: str | os.PathLike,
        right_path: str | os.PathLike,
        rectify_maps: tuple[str | os.PathLike, str | os.PathLike] | None = None,
        calibration: StereoCalibration | None = None,
        sensor_size: tuple[int, int] | None = None,
    ) -> StereoEventSource:
        """A stereo source over two event files of one kind (DSEC ``events.h5``, ``.raw``, ``.npz``).

        Rectification, in this order of preference: ``rectify_maps`` given; a ``rectify_map.h5``
        beside each DSEC ``events.h5``; maps computed from ``calibration``; otherwise none (the
        events are taken as rectified). ``sensor_size`` (H, W) is for files that do not say it;
        it defaults to the rectify maps' size, then to the files' own.
        """
        paths = (Path(left_path), Path(right_path))
        for path in paths:
            if path.exists():  # a folder, a FIFO or a device is named as such (absent: by the reader)
                check_regular_file(path)
        if sensor_size is not None:
            sensor_size = check_image_size(*sensor_size, "sensor_size (--sensor-size)")
        if all(path.is_file() for path in paths) and os.path.samefile(*paths):
            warnings.warn(
                f"{paths[0]}: given as both the left and the right events: the two views are identical, "
                "so no depth can come of them (give the right camera's file as RIGHT)",
                SameFileWarning,
                stacklevel=2,
            )
        if paths[0].suffix.lower() != paths[1].suffix.lower():
            raise EventsError(
                f"left and right files are of different kinds: {paths[0].name}, {paths[1].name}"
            )
        maps, how = choose_rectification(paths, rectify_maps, calibration)
        size_from = "--sensor-size" if sensor_size is not None else f"the {how}"
        sensor_size = sensor_size_of(sensor_size, maps)
        height, width = sensor_size if sensor_size is not None else (None, None)
        left, right = (_opened_within_sensor(path, height, width, size_from) for path in paths)
        lookups = (
            (None, None)
            if maps is None
            else tuple(
                RectifyLookup(m, name=f"{camera} rectify map ({how})") for camera, m in zip(CAMERAS, maps)
            )
        )
        source = cls(left, right, *lookups, rectification=how)
        check_calibration_fits(calibration, source)
        return source

    def __repr__(self) -> str:
        names = ", ".join(source.name for source in self.sources.values())
        return f"StereoEventSource({names}, {self.height}x{self.width}, t={list(self.common_range)} us)"

    def window_inside(self, timestamp_us: int, config: RepresentationConfig) -> bool:
        """Whether the window of a frame at ``timestamp_us`` lies inside :attr:`common_range`.

        A time window ``[t - window_us, t)`` must start at or after the first shared event; a count
        window (the newest events before ``t``) needs a shared event before ``t``. Either must end
        by the last shared event (``t <= last + 1``): later frames would show stale events.
        """
        first, last = self.common_range
        start = timestamp_us - config.window_us if config.window == "time" else timestamp_us - 1
        return first <= start and timestamp_us <= last + 1

    def windows(self, timestamp_us: int, config: RepresentationConfig) -> tuple[Events, Events]:
        """The rectified left and right event windows before ``timestamp_us``
        (:meth:`raw_windows`, then each camera's rectification)."""
        raw = self.raw_windows(timestamp_us, config)
        rectified = tuple(self.lookups[camera].apply(events) for camera, events in zip(CAMERAS, raw))
        for camera, before, after in zip(CAMERAS, raw, rectified):
            self._check_inside(camera, before, after, timestamp_us)
        return rectified

    def _check_inside(self, camera: str, raw: Events, rectified: Events, timestamp_us: int) -> None:
        """Refuse a window most of whose events fall outside the sensor or the rectified image
        (a rectify map or a sensor size that does not fit the recording): frames of it would be empty."""
        total = len(raw) + raw.dropped_outside
        _check_inside_sensor(
            f"{self.sources[camera].name}: the window before {timestamp_us} us",
            total,
            total - len(rectified),
            rectified,
            self.rectification,
        )

    def raw_windows(self, timestamp_us: int, config: RepresentationConfig) -> tuple[Events, Events]:
        """The left and right event windows before ``timestamp_us``, as the sensors gave them.

        ``"count"``: the newest N_e events of each camera before the timestamp (N_e of
        :meth:`~evstereo.data.config.RepresentationConfig.events_for` at this source's rectified
        size), both then clipped to the time span both windows cover. ``"time"``: ``[t - window_us, t)``
        clipped to :attr:`common_range`. Both are empty when a camera has no event before ``t``.
        """
        left, right = self.sources["left"], self.sources["right"]
        if config.window == "count":
            count = config.events_for(self.height, self.width)
            left_events = left.read_newest(count, timestamp_us)
            right_events = right.read_newest(count, timestamp_us)
            if len(left_events) and len(right_events):
                start = max(int(left_events.t[0]), int(right_events.t[0]))
                stop = min(int(left_events.t[-1]), int(right_events.t[-1])) + 1
            else:
                start = stop = 0
            left_events = left_events.time_window(start, stop)
            right_events = right_events.time_window(start, stop)
        else:
            start = max(timestamp_us - config.window_us, self.common_range[0])
            stop = min(timestamp_us, self.common_range[1] + 1)
            left_events, right_events = left.read_window(start, stop), right.read_window(start, stop)
        return left_events, right_events

    def representation(self, timestamp_us: int, config: RepresentationConfig) -> FrameRepresentation:
        """MES codes and motion maps (H, W) of both cameras' windows before ``timestamp_us``."""
        windows = self.windows(timestamp_us, config)
        (left_code, left_motion), (right_code, right_motion) = (
            camera_representation(events, self.height, self.width, config) for events in windows
        )
        return FrameRepresentation(
            left_code, right_code, left_motion, right_motion, len(windows[0]), len(windows[1])
        )

    def network_input(
        self, timestamp_us: int, config: RepresentationConfig, device: torch.device | str = "cpu"
    ) -> dict[str, torch.Tensor]:
        """The model's input for the frame at ``timestamp_us``, a batch of one on ``device``:
        ``left_mes``, ``right_mes`` float32 (1, L, H, W) and ``left_motion``, ``right_motion``
        float32 (1, 1, H, W), exactly the data set's sample of that frame (unpadded, unaugmented).

        The MES goes straight to the network, without the int8 code the data set stores and
        augments (:func:`~evstereo.data.representation.network_tensors` expands it; the two are
        equal, the code being lossless)."""
        tensors = {}
        for camera, events in zip(CAMERAS, self.windows(timestamp_us, config)):
            mes, motion = mes_and_motion(
                events, self.height, self.width, config.num_channels, None, config.tau_us
            )
            tensors[f"{camera}_mes"] = torch.from_numpy(mes)[None].to(device)
            tensors[f"{camera}_motion"] = torch.from_numpy(motion)[None].to(device)
        return {key: tensors[key] for key in NETWORK_INPUTS}

    def close(self) -> None:
        """Close the sources that hold files (they reopen on the next read)."""
        for source in self.sources.values():
            close = getattr(source, "close", None)
            if close is not None:
                close()


def check_calibration_fits(calibration: StereoCalibration | None, source: StereoEventSource) -> None:
    """Refuse a calibration made for other sensors or another rectified size than ``source``'s.

    Depth is ``focal * baseline / disparity`` with the focal length in pixels of the calibration's
    rectified image: a calibration of 480x640 images used for a 48x64 recording gives depth ten
    times too far, without any other sign.

    Raises:
        CalibrationError: naming the file and both sizes.
    """
    if calibration is None:
        return
    recording = {"left": source.sources["left"], "right": source.sources["right"]}
    for camera, calibrated in (("left", calibration.left), ("right", calibration.right)):
        raw = (recording[camera].height, recording[camera].width)
        if (calibrated.height, calibrated.width) != raw or (
            calibrated.rect_height,
            calibrated.rect_width,
        ) != (source.height, source.width):
            raise CalibrationError(
                f"{calibration.source}: the {camera} camera is calibrated as a {calibrated.height}x"
                f"{calibrated.width} sensor rectified to {calibrated.rect_height}x{calibrated.rect_width}, "
                f"but the recording's is {raw[0]}x{raw[1]} rectified to {source.height}x{source.width} "
                f"(rectification: {source.rectification}); its depth would be wrong: give this rig's calibration"
            )


def _opened_within_sensor(path: Path, height: int | None, width: int | None, size_from: str) -> EventSource:
    """The event source of ``path`` on a ``height`` x ``width`` sensor (None: the file's own size),
    refused when most of its events lie beyond it. A file read whole is judged by all its events, a
    lazy one by its first :data:`SENSOR_SAMPLE_EVENTS`; the reader's warning of dropped events is
    given only when the source is not refused (an error alone says it all)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        source = open_event_source(path, height, width)
        sample = getattr(source, "events", None)
        if sample is None:
            sample = source.read_indices(0, SENSOR_SAMPLE_EVENTS)
    what = source.name if height is None else f"{source.name} (its sensor size taken from {size_from})"
    _check_inside_sensor(what, len(sample) + sample.dropped_outside, sample.dropped_outside, sample)
    for warning in caught:
        warnings.warn_explicit(warning.message, warning.category, warning.filename, warning.lineno)
    return source


def _check_inside_sensor(what: str, total: int, outside: int, image: Events, rectification: str = "") -> None:
    if total >= MIN_EVENTS_TO_JUDGE and outside > MAX_OUTSIDE_FRACTION * total:
        how = f" (rectification: {rectification})" if rectification else ""
        raise EventsError(
            f"{what}: {outside} of {total} events fall outside the {image.height}x{image.width} image{how}; "
            "the rectify map or the sensor size does not fit this recording"
        )


def _beside_maps(paths: tuple[Path, Path]) -> tuple[Path, Path] | None:
    """The ``rectify_map.h5`` beside each DSEC ``events.h5`` of ``paths``, or None when there is
    none beside either (or the files are not DSEC's).

    Raises:
        EventFileError / EventsError: a map beside one camera's events only (the other camera would
            not be rectified), or one that is not a regular file.
    """
    if not all(p.suffix.lower() in (".h5", ".hdf5") for p in paths):
        return None
    beside = tuple(rectify_map_beside(p) for p in paths)
    present = [b for b in beside if os.path.lexists(b)]
    for path in present:
        check_regular_file(path, "rectify map")
    if len(present) == 1:
        missing = beside[1] if present[0] == beside[0] else beside[0]
        raise EventsError(
            f"{present[0]} lies beside one camera's events, but {missing} is missing: the other camera "
            "would not be rectified; give both maps (or --rectify-maps)"
        )
    return beside if present else None


def choose_rectification(
    paths: tuple[Path, Path],
    rectify_maps: tuple[str | os.PathLike, str | os.PathLike] | None,
    calibration: StereoCalibration | None,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """The two rectify maps float32 (H, W, 2) for the event files ``paths`` (None: events taken as
    rectified) and where they came from, in the order of :meth:`StereoEventSource.from_files`.
    Maps read from files are checked against ``calibration`` (:func:`check_maps_fit_calibration`)."""
    if rectify_maps is not None:
        files = tuple(Path(m) for m in rectify_maps)
        how = f"given rectify maps {files[0]}, {files[1]}"
    else:
        files, how = _beside_maps(paths), f"{RECTIFY_MAP_FILE} beside each {EVENTS_FILE}"
    if files is None:
        return rectification_from_calibration(calibration)
    maps = (load_rectify_map(files[0]), load_rectify_map(files[1]))
    check_maps_fit_calibration(maps, files, calibration)
    return maps, how


def check_maps_fit_calibration(
    maps: tuple[np.ndarray, np.ndarray],
    files: tuple[Path, Path],
    calibration: StereoCalibration | None,
) -> None:
    """Compare the left and right rectify maps float32 (H, W, 2) read from ``files`` with those the
    calibration computes, on a grid of :data:`MAP_CHECK_STEP` pixels; nothing to compare without a
    calibration, or for a calibration of another sensor size (:func:`check_calibration_fits` refuses
    that).

    Raises:
        CalibrationError: the maps are swapped (each fits the other camera of the calibration).

    Warns:
        MapCalibrationWarning: a map more than :data:`MAP_CALIBRATION_TOLERANCE_PX` (median) from
            the calibration's: the events are rectified by the maps, the depth comes from the
            calibration.
    """
    if calibration is None:
        return
    cameras = (calibration.left, calibration.right)
    if any(m.shape[:2] != (c.height, c.width) for m, c in zip(maps, cameras)):
        return
    ys, xs = (
        axis.ravel()
        for axis in np.mgrid[0 : maps[0].shape[0] : MAP_CHECK_STEP, 0 : maps[0].shape[1] : MAP_CHECK_STEP]
    )
    computed = [rectified_points(camera, xs, ys) for camera in cameras]
    distance = [[float(np.median(np.linalg.norm(m[ys, xs] - c, axis=1))) for c in computed] for m in maps]
    fits = MAP_CALIBRATION_TOLERANCE_PX
    if distance[0][0] <= fits and distance[1][1] <= fits:
        return
    if distance[0][1] <= fits and distance[1][0] <= fits:
        raise CalibrationError(
            f"{files[0]} and {files[1]} are swapped: by {calibration.source} the first is the right "
            f"camera's rectify map (median {distance[0][1]:.2f} px from it, {distance[0][0]:.2f} px from "
            "the left's); give the left camera's map first"
        )
    warnings.warn(
        f"{files[0]}, {files[1]}: the rectify maps lie a median {distance[0][0]:.2f} px (left) and "
        f"{distance[1][1]:.2f} px (right) from those of {calibration.source}; the events are rectified "
        "with the maps and the depth comes from the calibration, so give the maps of that calibration",
        MapCalibrationWarning,
        stacklevel=2,
    )


def rectification_from_calibration(
    calibration: StereoCalibration | None,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """The two rectify maps float32 (H, W, 2) computed from ``calibration`` and where they came
    from, or (None, :data:`AS_RECTIFIED`) without one."""
    if calibration is None:
        return None, AS_RECTIFIED
    maps = (
        rectify_map_from_calibration(calibration.left),
        rectify_map_from_calibration(calibration.right),
    )
    return maps, f"maps computed from {calibration.source}"


def sensor_size_of(
    sensor_size: tuple[int, int] | None, maps: tuple[np.ndarray, np.ndarray] | None
) -> tuple[int, int] | None:
    """The raw sensors' (H, W): ``sensor_size`` when given, else the rectify maps' (H, W, 2) size,
    else None (the event files say it)."""
    if sensor_size is not None:
        return tuple(sensor_size)
    return None if maps is None else tuple(int(n) for n in maps[0].shape[:2])
