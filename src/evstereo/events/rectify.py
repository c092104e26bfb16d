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
from evstereo.limits import MAX_IMAGE_SIDE


def load_rectify_map(path: str | os.PathLike) -> np.ndarray:
    """Read ``/rectify_map`` from a DSEC ``rectify_map.h5``: float32 (H, W, 2).

    The declared shape and type are checked before the data is read: (H, W, 2) numbers with H and
    W within :data:`~evstereo.limits.MAX_IMAGE_SIDE` (a 1 KB file can declare 32768 x 32768 x 2).
    """
    path = Path(path)
    if not path.exists():
        raise EventFileError(f"{path}: rectify map not found")
    check_regular_file(path, "rectify map")
    try:
        file = h5py.File(path, "r")
    except OSError as exc:
        raise EventFileError(f"{path}: not a readable HDF5 file ({exc})") from exc
    try:
        with file as f:
            dataset = f.get("rectify_map")
            if not isinstance(dataset, h5py.Dataset):
                found = "missing" if dataset is None else "a group, not a dataset"
                raise EventFileError(f"{path}: a readable HDF5 file, but its '/rectify_map' is {found}")
            _check_declared_map(path, dataset.shape, dataset.dtype)
            rectify_map = dataset[()]
    except OSError as exc:
        raise EventFileError(f"{path}: cannot read '/rectify_map' ({exc})") from exc
    bad = ~np.isfinite(rectify_map)
    if bad.any():
        raise EventFileError(
            f"{path}: rectify_map holds {int(bad.sum())} values that are NaN or infinite; a rectify map must be finite"
        )
    return rectify_map.astype(np.float32, copy=False)


def _check_declared_map(path: Path, shape: tuple, dtype: np.dtype) -> None:
    if len(shape) != 3 or shape[2] != 2:
        raise EventFileError(f"{path}: rectify_map has shape {shape}, expected (H, W, 2)")
    if dtype.kind not in "fiu":
        raise EventFileError(f"{path}: rectify_map holds {dtype} values, expected numbers")
    if not (1 <= shape[0] <= MAX_IMAGE_SIDE and 1 <= shape[1] <= MAX_IMAGE_SIDE):
        raise EventFileError(
            f"{path}: rectify_map declares {shape[0]}x{shape[1]} pixels; a sensor has 1 to "
            f"{MAX_IMAGE_SIDE} pixels a side (nothing was read)"
        )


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
    return rectified_points(camera, xs.ravel(), ys.ravel()).reshape(camera.height, camera.width, 2)


def rectified_points(camera: CameraCalibration, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Rectified positions float32 (N, 2) of the raw pixels ``(xs, ys)`` (N,), as in
    :func:`rectify_map_from_calibration`."""
    points = np.stack([xs, ys], axis=-1).astype(np.float64)[:, None, :]
    rectified = cv2.undistortPoints(
        points,
        camera.camera_matrix,
        camera.distortion,
        R=camera.rect_rotation,
        P=camera.rect_camera_matrix,
    )
    return rectified.reshape(-1, 2).astype(np.float32)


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
