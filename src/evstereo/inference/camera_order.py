"""Are LEFT and RIGHT, and their rectify maps, given in the right order? A look at one frame.

In a rectified pair the right camera sees a point ``d >= 0`` pixels left of where the left camera
sees it, on the same row. The proxy matcher (:func:`~evstereo.proxy.proxy_labels`), which searches
``0 .. D - 1`` along rows, counts the confident matches of the frame in three readings:

* **as given**;
* **cameras swapped**: the two images mirrored left to right, which turns the negative disparities
  of a swapped pair into positive ones;
* **maps swapped**: each camera's events rectified with the other camera's map (only where the two
  maps differ): rows that do not meet find few matches.

A reading that finds :data:`SWAP_RATIO` times the matches of the order given says that order is
wrong. Matches below one pixel fit both camera orders and are not counted. The images are halved
in both directions first (about 0.2 s at 480x640 on two cores), and a frame larger than 960x2560
is looked at in its centre.

The answer is a doubt, not a proof (a scene at infinity has no disparity either way), so it is
warned about in one line (:class:`CameraOrderWarning`), never refused.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from evstereo.data.config import RepresentationConfig
from evstereo.data.layout import CAMERAS
from evstereo.data.source import StereoEventSource
from evstereo.events import Events, event_count_images
from evstereo.proxy import proxy_labels

#: Matches below this disparity (pixels of the halved images) fit either order and are not counted.
MIN_DISPARITY = 1.0
#: The largest disparity searched on the halved images (64 pixels of the frame).
MAX_SEARCH = 32
#: The most rows and columns of the halved images looked at (the centre of a larger frame).
MAX_LOOK_SIZE = (480, 1280)
#: Another reading must give this many times the matches of the order given ...
SWAP_RATIO = 3.0
#: ... and at least this many (and this fraction of the halved image's pixels).
MIN_MATCHES = 50
MIN_MATCHED_FRACTION = 0.005


class CameraOrderWarning(UserWarning):
    """The left and right events, or their rectify maps, look given the other way round."""


@dataclass(frozen=True)
class CameraOrderEvidence:
    """Confident matches at one pixel or more of disparity in each reading of one frame.

    Attributes:
        as_given, cameras_swapped: the order given, and the cameras the other way round.
        maps_swapped: each camera rectified with the other's map; None when both have one map.
        pixels: the halved image's pixels.
    """

    as_given: int
    cameras_swapped: int
    maps_swapped: int | None
    pixels: int

    def _beats_as_given(self, matches: int | None) -> bool:
        enough = max(MIN_MATCHES, MIN_MATCHED_FRACTION * self.pixels)
        return matches is not None and matches >= enough and matches >= SWAP_RATIO * max(self.as_given, 1)

    @property
    def cameras_look_swapped(self) -> bool:
        return self._beats_as_given(self.cameras_swapped)

    @property
    def maps_look_swapped(self) -> bool:
        return self._beats_as_given(self.maps_swapped)


def _halved_counts(events: Events, height: int, width: int) -> np.ndarray:
    """Events per pixel of a (H, W) image -> (H // 2, W // 2), each the sum of a 2 x 2 block, cut
    to its central :data:`MAX_LOOK_SIZE` (the matcher's costs grow with the pixels)."""
    counts = event_count_images(events, height, width).sum(axis=0)
    height, width = height // 2 * 2, width // 2 * 2
    halved = counts[:height, :width].reshape(height // 2, 2, width // 2, 2).sum(axis=(1, 3))
    rows, columns = (min(n, limit) for n, limit in zip(halved.shape, MAX_LOOK_SIZE))
    top, left = (halved.shape[0] - rows) // 2, (halved.shape[1] - columns) // 2
    return halved[top : top + rows, left : left + columns]


def _matches(left: np.ndarray, right: np.ndarray, search: int) -> int:
    disparity = proxy_labels(np.ascontiguousarray(left), np.ascontiguousarray(right), search).disparity
    return int(np.count_nonzero(disparity >= MIN_DISPARITY))


def _maps_differ(source: StereoEventSource) -> bool:
    left, right = (source.lookups[camera] for camera in CAMERAS)
    return left is not None and right is not None and not np.array_equal(left.table, right.table)


def camera_order_evidence(
    source: StereoEventSource, timestamp_us: int, representation: RepresentationConfig
) -> CameraOrderEvidence:
    """The three readings of the frame at ``timestamp_us`` of ``source``."""
    height, width = source.height, source.width
    left, right = (_halved_counts(e, height, width) for e in source.windows(timestamp_us, representation))
    search = min(MAX_SEARCH, left.shape[1] // 3)
    if search < 2:
        return CameraOrderEvidence(0, 0, None, left.size)
    maps_swapped = None
    if _maps_differ(source):
        exchanged = StereoEventSource(
            source.sources["left"],
            source.sources["right"],
            source.lookups["right"],
            source.lookups["left"],
            rectification=f"{source.rectification}, exchanged",
            common_range=source.common_range,
        )
        windows = exchanged.windows(timestamp_us, representation)
        maps_swapped = _matches(*(_halved_counts(e, height, width) for e in windows), search)
    return CameraOrderEvidence(
        _matches(left, right, search),
        _matches(left[:, ::-1], right[:, ::-1], search),
        maps_swapped,
        left.size,
    )


def warn_if_cameras_look_swapped(
    source: StereoEventSource, timestamps: list[int], representation: RepresentationConfig
) -> CameraOrderEvidence:
    """Read the middle one of the frames ``timestamps`` (µs, at least one) and warn in one line
    (:class:`CameraOrderWarning`) when the cameras or their maps look swapped; returns the evidence."""
    evidence = camera_order_evidence(source, timestamps[len(timestamps) // 2], representation)
    left, right = (source.sources[camera].name for camera in CAMERAS)
    if evidence.cameras_look_swapped:
        warnings.warn(
            f"{left} and {right} look swapped: {evidence.cameras_swapped} confident matches fit them the "
            f"other way round, {evidence.as_given} the order given; swap them (the left camera's events go first)",
            CameraOrderWarning,
            stacklevel=2,
        )
    elif evidence.maps_look_swapped:
        warnings.warn(
            f"the rectify maps of {left} and {right} look swapped ({source.rectification}): "
            f"{evidence.maps_swapped} confident matches fit each camera rectified with the other's map, "
            f"{evidence.as_given} the maps as given; swap them (the left camera's map goes first)",
            CameraOrderWarning,
            stacklevel=2,
        )
    return evidence
