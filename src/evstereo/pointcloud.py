"""Point clouds from disparity maps: 3D points in the rectified left camera's frame, as PLY files.

A pixel ``(u, v)`` of disparity ``d`` is the point ``(X, Y, Z) / W`` with
``(X, Y, Z, W) = Q (u, v, d, 1)``, ``Q`` the calibration's disparity-to-depth matrix (OpenCV's
convention, DSEC's ``disparity_to_depth.cams_03``): metres, ``x`` to the right, ``y`` down, ``z``
along the optical axis of the rectified left camera. Only pixels with a disparity above 0 whose
depth lies in the range asked are kept.

PLY (binary, little-endian): ``x, y, z`` float32 and ``red, green, blue`` uint8 per vertex, no
faces; the header's comments say the frame, the units and the timestamp. It loads in the usual
readers (Open3D, plyfile, MeshLab, CloudCompare).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from evstereo.errors import InvalidArgumentError
from evstereo.io_utils import atomic_output

PLY_VERTEX = np.dtype(
    [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")]
)


def check_depth_range(depth_range: Sequence[float], option: str = "--depth-range") -> tuple[float, float]:
    """``(near, far)`` in metres if ``0 < near < far`` and both are finite."""
    near, far = (float(v) for v in depth_range)
    if not (np.isfinite(near) and np.isfinite(far) and 0 < near < far):
        raise InvalidArgumentError(
            f"{option} must be NEAR FAR metres with 0 < NEAR < FAR, got {near:g} {far:g}"
        )
    return near, far


def disparity_points(
    disparity: np.ndarray, q_matrix: np.ndarray, depth_range: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The 3D points of a disparity map (see the module doc).

    Args:
        disparity: (H, W) pixels; 0 or less: no estimate.
        q_matrix: (4, 4) disparity-to-depth matrix.
        depth_range: (near, far) metres; points outside are left out.

    Returns:
        points: float32 (N, 3) metres; pixels: int64 (N,) flat indices ``v * W + u`` of their pixels.
    """
    disparity = np.asarray(disparity, np.float64)
    height, width = disparity.shape
    v, u = np.nonzero(disparity > 0)
    homogeneous = np.stack([u, v, disparity[v, u], np.ones(u.shape)], axis=0)
    x, y, z, w = np.asarray(q_matrix, np.float64) @ homogeneous
    with np.errstate(divide="ignore", invalid="ignore"):
        points = np.stack([x / w, y / w, z / w], axis=1)
    near, far = depth_range
    keep = (w > 0) & np.isfinite(points).all(axis=1) & (points[:, 2] >= near) & (points[:, 2] <= far)
    return points[keep].astype(np.float32), (v * width + u)[keep].astype(np.int64)


def write_ply(
    path: str | os.PathLike, points: np.ndarray, colours: np.ndarray, comments: Sequence[str] = ()
) -> Path:
    """Write ``points`` (N, 3) metres with ``colours`` uint8 RGB (N, 3) as a binary PLY, atomically."""
    points = np.asarray(points, np.float32)
    colours = np.asarray(colours, np.uint8)
    if points.ndim != 2 or points.shape[1] != 3 or colours.shape != points.shape:
        raise ValueError(f"points and colours must both be (N, 3), got {points.shape} and {colours.shape}")
    vertices = np.empty(len(points), PLY_VERTEX)
    for axis, name in enumerate("xyz"):
        vertices[name] = points[:, axis]
    for channel, name in enumerate(("red", "green", "blue")):
        vertices[name] = colours[:, channel]
    lines = ["ply", "format binary_little_endian 1.0"]
    lines += [f"comment {' '.join(comment.split())}" for comment in comments]
    lines += [f"element vertex {len(points)}"]
    lines += [f"property float {name}" for name in "xyz"]
    lines += [f"property uchar {name}" for name in ("red", "green", "blue")]
    lines += ["end_header"]
    header = ("\n".join(lines) + "\n").encode("ascii")
    path = Path(path)
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header)
            f.write(vertices.tobytes())
    return path
