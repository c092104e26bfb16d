"""Event rectification with DSEC-style rectify maps.

A rectify map is float32 (H, W, 2): ``map[y, x] = (x_rect, y_rect)``, the rectified position of
raw pixel (x, y). Rectified positions are rounded to the nearest pixel; events that land outside the
rectified image are dropped and counted.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import h5py
import numpy as np

from evstereo.calibration import CameraCalibration
from evstereo.events.container import Events, EventsError
from evstereo.events.dsec_h5 import EventFileError, check_regular_file
from evstereo.io_utils import atomic_output


def load_rectify_map(path: str | os.PathLike) -> np.ndarray:
    """Read ``/rectify_map`` from a DSEC ``rectify_map.h5``: float32 (H, W, 2)."""
    path = Path(path)
    if not path.exists():
        raise EventFileError(f"{path}: rectify map not found")
    check_regular_file(path, "rectify map")
    try:
        with h5py.File(path, "r") as f:
            if "rectify_map" not in f:
                raise EventFileError(f"{path}: missing dataset 'rectify_map'")
            rectify_map = f["rectify_map"][()]
    except OSError as exc:
        raise EventFileError(f"{path}: not a readable HDF5 file ({exc})") from exc
    if rectify_map.ndim != 3 or rectify_map.shape[2] != 2:
        raise EventFileError(f"{path}: rectify_map has shape {rectify_map.shape}, expected (H, W, 2)")
    if rectify_map.dtype.kind not in "fiu":
        raise EventFileError(f"{path}: rectify_map holds {rectify_map.dtype} values, expected numbers")
    bad = ~np.isfinite(rectify_map)
    if bad.any():
        raise EventFileError(
            f"{path}: rectify_map holds {int(bad.sum())} values that are NaN or infinite; a rectify map must be finite"
        )
    return rectify_map.astype(np.float32, copy=False)


def write_rectify_map(path: str | os.PathLike, rectify_map: np.ndarray) -> Path:
    """Write a float32 (H, W, 2) rectify map as DSEC's ``rectify_map.h5`` (atomically)."""
    path = Path(path)
    with atomic_output(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("rectify_map", data=np.asarray(rectify_map, np.float32))
    return path


def identity_rectify_map(height: int, width: int) -> np.ndarray:
    """The map of an already rectified camera: ``map[y, x] = (x, y)``; float32 (H, W, 2)."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    return np.stack([xs, ys], axis=-1)


def rectify_map_from_calibration(camera: CameraCalibration) -> np.ndarray:
    """Rectify map of one camera computed with OpenCV's ``undistortPoints``: float32 (H, W, 2)."""
    ys, xs = np.mgrid[0 : camera.height, 0 : camera.width]
    points = np.stack([xs.ravel(), ys.ravel()], axis=-1).astype(np.float64)[:, None, :]
    rectified = cv2.undistortPoints(
        points,
        camera.camera_matrix,
        camera.distortion,
        R=camera.rect_rotation,
        P=camera.rect_camera_matrix,
    )
    return rectified.reshape(camera.height, camera.width, 2).astype(np.float32)


def rectify_events(
    events: Events,
    rectify_map: np.ndarray,
    height: int | None = None,
    width: int | None = None,
) -> Events:
    """Move events to their rectified pixel.

    Args:
        events: raw events; their sensor size must equal the map's (H, W).
        rectify_map: float32 (H, W, 2).
        height, width: size of the rectified image (default: the map's).

    Returns:
        Events on the rectified image, in the same order; ``dropped_outside`` counts the events
        whose rectified position (rounded to the nearest pixel) falls outside it.
    """
    map_h, map_w = rectify_map.shape[:2]
    if (events.height, events.width) != (map_h, map_w):
        raise EventsError(
            f"rectify map is {map_h}x{map_w} but the events come from a {events.height}x{events.width} sensor"
        )
    height = map_h if height is None else height
    width = map_w if width is None else width
    xy = rectify_map[events.y, events.x]
    x = np.rint(xy[:, 0])
    y = np.rint(xy[:, 1])
    inside = (x >= 0) & (y >= 0) & (x < width) & (y < height)
    dropped = int(len(events) - np.count_nonzero(inside))
    if dropped:
        x, y = x[inside], y[inside]
        t, p = events.t[inside], events.p[inside]
    else:
        t, p = events.t, events.p
    return Events.unchecked(
        x.astype(np.uint16), y.astype(np.uint16), t, p, height, width, dropped_outside=dropped
    )
