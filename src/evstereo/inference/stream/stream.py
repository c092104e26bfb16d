"""``StereoStream``: disparity (and depth) frames from two cameras' live event packets.

Packets of each camera are pushed as they arrive, in camera time, of any size, the two cameras at
their own pace. Frames lie on the grid ``predict`` uses for a recording: every ``1 / rate_hz`` s
after the first time both cameras recorded, frame ``k = 1, 2, ...`` at ``first + k / rate_hz``
(rounded to the µs), kept where its window lies inside the recorded time. A frame is *due* once
both cameras delivered an event at or after its grid time: no later event can fall into its
window, which ends just before the frame. A push returns the frames it made due, computed with
the :class:`~evstereo.data.StereoEventSource` of the two buffers, so each is the frame ``predict``
computes from the recorded files.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import torch

from evstereo.calibration import StereoCalibration
from evstereo.data.config import RepresentationConfig
from evstereo.data.layout import CAMERAS
from evstereo.data.rectification import RectifyLookup
from evstereo.data.source import StereoEventSource, check_calibration_fits
from evstereo.errors import InvalidArgumentError
from evstereo.events import Events, EventsError, InMemoryEventSource, identity_rectify_map
from evstereo.inference.camera_order import warn_if_cameras_look_swapped
from evstereo.inference.predictor import (
    DEFAULT_RATE_HZ,
    Predictor,
    PredictorOptions,
    Rectification,
    rate_frame_time,
    rate_frames_until,
)
from evstereo.inference.stream.buffer import DEFAULT_BUFFER_BOUND, BufferBound, CameraBuffer
from evstereo.inference.stream.packets import packet_events
from evstereo.limits import MAX_RATE_HZ, check_image_size

#: The furthest apart (µs) a packet's newest event and the other camera's newest event may be: one
#: camera may stall or start late, but not by hours; further apart, the two clocks differ.
MAX_CLOCK_GAP_US = 3_600_000_000


@dataclass(frozen=True, eq=False)
class StreamFrame:
    """One frame of a stream.

    Attributes:
        index: 0, 1, ... in the order frames are made (``predict``'s file number for the recording).
        timestamp_us: the frame time; its window holds events before it.
        disparity: float32 (H, W) pixels in the rectified left view, >= 0.
        depth: float32 (H, W) metres, 0 where there is no estimate; None without a calibration.
        left_polarity: int8 (H, W) newest left event polarity per pixel (+1, -1, 0), or None.
    """

    index: int
    timestamp_us: int
    disparity: np.ndarray
    depth: np.ndarray | None
    left_polarity: np.ndarray | None = None


class StereoStream:
    """Frames from live left and right event packets (see the module doc).

    Args:
        model: a trained model; it is put in eval mode and run as it is
            (:meth:`~evstereo.inference.predictor.Predictor.from_model`).
        representation: the event windows and their representation (the checkpoint's).
        rate_hz: frames per second.
        sensor_size: (height, width) of the raw sensors; default: the rectify maps' size.
        rectify_maps: float32 (H, W, 2) of the left and right camera; default: computed from
            ``calibration``; without either, the events are taken as rectified.
        calibration: gives depth (and the rectification when no maps are given).
        device: where the model runs.
        buffer_bound: the most events a camera's buffer holds while the other camera lags, and
            what a packet past it does (:class:`~evstereo.inference.stream.buffer.BufferBound`:
            10,000,000 events, refused, by default).
        hints: for a hint-trained model, where each frame's hints come from: a hint source
            (:mod:`evstereo.data.hints`), called with the frame's
            :class:`~evstereo.data.hints.HintRequest` (its ``timestamp_us``, its number ``frame``,
            its event ``windows()``) and returning :class:`~evstereo.data.hints.HintMaps` (a LiDAR
            scan projected for that time, say), e.g. :class:`evstereo.guidance.ProxyHints` for the
            self-guided mode; None: no hints. ``from_checkpoint(..., hints="proxy")`` does the same.
        fast: the fast mode (:mod:`~evstereo.inference.fast_mode`: the network at half the frame's
            height and width); ``from_checkpoint(..., fast=True)`` does the same.

    :meth:`from_checkpoint` loads a checkpoint as ``predict`` does; :meth:`from_predictor` runs a
    :class:`~evstereo.inference.predictor.Predictor` already built.

    Attributes:
        predictor: what computes each frame.
        height, width: the rectified frame size (H x W) of the disparity and depth maps.
        representation, rate_hz, calibration, device: as given.
        rectification: where the rectification came from, in words.

    Memory: each camera keeps only what a coming frame can need, the newest ``num_events``
    before the next frame (count window) or the events from ``window_us`` before it (time
    window), plus what it delivered ahead of the other camera.

    Raises:
        ValueError: a rate that is not positive and finite, no sensor size, or a rectification
            that does not fit the sensor.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        representation: RepresentationConfig,
        *,
        rate_hz: float = DEFAULT_RATE_HZ,
        sensor_size: tuple[int, int] | None = None,
        rectify_maps: tuple[np.ndarray, np.ndarray] | None = None,
        calibration: StereoCalibration | None = None,
        device: torch.device | str = "cpu",
        buffer_bound: BufferBound = DEFAULT_BUFFER_BOUND,
        hints=None,
        fast: bool = False,
    ):
        predictor = Predictor.from_model(
            model, representation, calibration=calibration, device=device, fast=fast
        )
        predictor.use_hints(hints)
        rectification = Rectification.given_or_calibrated(rectify_maps, calibration, sensor_size)
        self._start(predictor, rate_hz, rectification, buffer_bound)

    @classmethod
    def from_predictor(
        cls,
        predictor: Predictor,
        *,
        rate_hz: float = DEFAULT_RATE_HZ,
        rectification: Rectification | None = None,
        buffer_bound: BufferBound = DEFAULT_BUFFER_BOUND,
    ) -> StereoStream:
        """A stream of ``predictor``'s frames, rectified as ``rectification`` says (default: as
        :meth:`Predictor.rectification` says)."""
        stream = cls.__new__(cls)
        stream._start(predictor, rate_hz, rectification or predictor.rectification(), buffer_bound)
        return stream

    @classmethod
    def from_checkpoint(
        cls,
        checkpoint: str | os.PathLike,
        *,
        rate_hz: float = DEFAULT_RATE_HZ,
        buffer_bound: BufferBound = DEFAULT_BUFFER_BOUND,
        **options,
    ) -> StereoStream:
        """A stream of a checkpoint written by ``evstereo train`` (or a shipped model's name), set up like ``predict``.

        Args:
            options: those of :class:`~evstereo.inference.predictor.PredictorOptions`:
                ``rectify_maps`` (the two cameras' ``rectify_map.h5`` files), ``calibration`` (a DSEC
                ``cam_to_cam.yaml``), ``sensor_size``, ``representation`` (changes to the
                checkpoint's representation config, e.g. ``{"window": "time", "window_us": 50000}``),
                ``device``, ``inference`` (``"soft"``, ``"local"`` or ``"wta"``), ``precision``,
                ``compiled``, ``onnx_model``, ``hints`` (``"proxy"`` only: the stream knows no frame
                in advance), ``fast``.
        """
        check_rate(rate_hz)
        if options.get("lidar") is not None or options.get("hints") not in (None, "proxy"):
            raise InvalidArgumentError(
                "a stream from a checkpoint takes hints='proxy' only; give other hints per frame as a "
                "hint source (StereoStream(model, ..., hints=source))"
            )
        predictor = Predictor(PredictorOptions(checkpoint, **options))
        return cls.from_predictor(predictor, rate_hz=rate_hz, buffer_bound=buffer_bound)

    def _start(
        self, predictor: Predictor, rate_hz: float, rectification: Rectification, bound: BufferBound
    ) -> None:
        check_rate(rate_hz)
        if rectification.sensor_size is None:
            raise InvalidArgumentError(
                "a stream needs the sensor size (height, width) when no rectify maps are given"
            )
        height, width = check_image_size(*rectification.sensor_size, "sensor_size")
        maps = rectification.maps or (identity_rectify_map(height, width),) * 2
        self._lookups = {camera: RectifyLookup(m) for camera, m in zip(CAMERAS, maps)}
        self.predictor = predictor
        self.rectification = rectification.description
        self.rate_hz = float(rate_hz)
        self._buffers = {
            camera: CameraBuffer(f"{camera} camera", height, width, bound.max_events, bound.on_overflow)
            for camera in CAMERAS
        }
        self._next_number = 1
        self._frames_made = 0
        checked = self._stereo_source((0, 0))  # refuses a rectification that does not fit the sensor
        check_calibration_fits(predictor.calibration, checked)
        self.height, self.width = checked.height, checked.width

    @property
    def representation(self) -> RepresentationConfig:
        return self.predictor.representation

    @property
    def calibration(self) -> StereoCalibration | None:
        return self.predictor.calibration

    @property
    def device(self) -> torch.device:
        return self.predictor.device

    def push_left(self, packet) -> list[StreamFrame]:
        """:meth:`push` a packet of the left camera."""
        return self.push("left", packet)

    def push_right(self, packet) -> list[StreamFrame]:
        """:meth:`push` a packet of the right camera."""
        return self.push("right", packet)

    def push(self, camera: str, packet) -> list[StreamFrame]:
        """Accept a packet of ``camera``'s events and return the frames it made due, oldest first.

        Args:
            camera: ``"left"`` or ``"right"``.
            packet: the camera's next events (:func:`~evstereo.inference.stream.packets.packet_events`), in
                time order and not before the camera's previous packet; may be empty.

        Raises:
            EventsError: a refused packet, naming the camera, the packet's number and the first
                bad index, or events hours from the other camera's (:data:`MAX_CLOCK_GAP_US`); the
                stream is then as it was before the call.
            ValueError: an unknown camera, or a model whose disparity is NaN or infinite (the
                packet is kept and the frame is tried again on the next push).
        """
        if camera not in self._buffers:
            raise InvalidArgumentError(f"camera must be 'left' or 'right', got {camera!r}")
        buffer = self._buffers[camera]
        source = f"{buffer.name}, packet {buffer.packets}"
        events = packet_events(packet, buffer.height, buffer.width, source)
        buffer.check_continues(events, source)
        self._check_same_clock(camera, events, source)
        buffer.check_room(events, source)
        buffer.append(events)
        return self._due_frames()

    def _check_same_clock(self, camera: str, events: Events, source: str) -> None:
        """Raise EventsError when ``events`` lie more than :data:`MAX_CLOCK_GAP_US` from the other
        camera's newest event: the two clocks do not count from the same origin, and no frame could
        ever be made (both buffers would only grow)."""
        other = self._buffers["right" if camera == "left" else "left"]
        if not len(events) or other.last_us is None:
            return
        gap = abs(int(events.t[-1]) - other.last_us)
        if gap > MAX_CLOCK_GAP_US:
            raise EventsError(
                f"{source}: refused: its events at {int(events.t[-1])} us are {gap / 3.6e9:.3g} h from the "
                f"{other.name}'s newest event at {other.last_us} us (at most {MAX_CLOCK_GAP_US / 3.6e9:g} h): "
                "the two cameras' clocks do not share an origin; synchronise them, or subtract each one's offset"
            )

    @property
    def buffered_events(self) -> dict[str, int]:
        """How many events each camera's buffer holds now (``{"left": n, "right": m}``)."""
        return {camera: len(buffer) for camera, buffer in self._buffers.items()}

    def _stereo_source(self, common_range: tuple[int, int]) -> StereoEventSource:
        sources = [
            InMemoryEventSource(self._buffers[camera].events(), self._buffers[camera].name)
            for camera in CAMERAS
        ]
        lookups = [self._lookups[camera] for camera in CAMERAS]
        return StereoEventSource(*sources, *lookups, self.rectification, common_range=common_range)

    def _due_frames(self) -> list[StreamFrame]:
        left, right = (self._buffers[camera] for camera in CAMERAS)
        if left.first_us is None or right.first_us is None:
            return []
        first, last = max(left.first_us, right.first_us), min(left.last_us, right.last_us)
        due = rate_frames_until(first, last, self.rate_hz)
        if due < self._next_number:
            return []
        source = self._stereo_source((first, last))
        frames = []
        for number in range(self._next_number, due + 1):
            timestamp = rate_frame_time(first, self.rate_hz, number)
            if not source.window_inside(timestamp, self.representation):
                continue
            index = self._frames_made + len(frames)
            if index == 0:
                warn_if_cameras_look_swapped(source, [timestamp], self.representation)
            prediction = self.predictor.predict(source, timestamp, f"stream frame at {timestamp} us", index)
            frames.append(
                StreamFrame(
                    index, timestamp, prediction.disparity, prediction.depth, prediction.left_polarity
                )
            )
        self._next_number = due + 1
        self._frames_made += len(frames)
        self._drop_unneeded(rate_frame_time(first, self.rate_hz, self._next_number))
        return frames

    def _drop_unneeded(self, next_timestamp: int) -> None:
        """Drop the events no frame at or after ``next_timestamp`` can read."""
        rep = self.representation
        for buffer in self._buffers.values():
            t = buffer.events().t
            if rep.window == "count":
                keep_from = int(np.searchsorted(t, next_timestamp, side="left")) - rep.events_for(
                    self.height, self.width
                )
            else:
                keep_from = int(np.searchsorted(t, next_timestamp - rep.window_us, side="left"))
            buffer.drop_before(keep_from)


def check_rate(rate_hz: float) -> None:
    """Raise :class:`InvalidArgumentError` unless ``rate_hz`` is a finite number of frames per
    second in ``(0, MAX_RATE_HZ]`` (frame times are whole microseconds: a higher rate repeats them)."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InvalidArgumentError(
            f"rate must be a positive, finite number of frames per second, got {rate_hz}"
        )
    if rate_hz > MAX_RATE_HZ:
        raise InvalidArgumentError(
            f"rate_hz must be at most {MAX_RATE_HZ:g} frames per second (one per microsecond), got {rate_hz:g}"
        )
