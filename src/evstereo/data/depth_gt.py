"""Depth ground truth (MVSEC, M3ED store metric depth, not disparity): checks and conversions.

Disparity of a rectified pair is ``d = f * b / Z`` (``f * b``: focal length times baseline, pixel
metres). A depth map marks "no depth" with NaN (MVSEC) or +inf (M3ED); a finite depth must be
positive, and anything else is refused with the file, the field and the frame named.
"""

from __future__ import annotations

import numpy as np

from evstereo.data.errors import DatasetError


def check_focal_baseline(value: float, where: str) -> float:
    """``value`` as a float when it is finite and positive, else a :class:`DatasetError` naming ``where``."""
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise DatasetError(f"{where}: focal length times baseline must be finite and positive, got {value}")
    return value


def disparity_from_depth(depth: np.ndarray, focal_baseline: float, invalid: str, where: str) -> np.ndarray:
    """float32 (H, W) disparity ``f * b / Z``, 0 where the map has no depth.

    Args:
        depth: (H, W) metres.
        focal_baseline: f * b, pixel metres.
        invalid: the map's "no depth" marker: ``"nan"`` (MVSEC; +inf is accepted too) or ``"inf"``
            (M3ED, where a NaN is refused).
        where: the file, field and frame, for the error.

    Raises:
        DatasetError: a depth of zero or below, or a NaN where the marker is +inf.
    """
    depth = np.asarray(depth, dtype=np.float64)
    finite = np.isfinite(depth)
    if invalid == "inf" and np.isnan(depth).any():
        raise DatasetError(f"{where}: holds NaN depth; this data set marks pixels without depth with +inf")
    bad = finite & (depth <= 0)
    if bad.any():
        row, column = (int(v) for v in np.argwhere(bad)[0])
        raise DatasetError(
            f"{where}: depth {depth[row, column]} m at pixel (x={column}, y={row}); a depth must be positive"
        )
    disparity = np.zeros(depth.shape, np.float32)
    disparity[finite] = (focal_baseline / depth[finite]).astype(np.float32)
    return disparity


def depth_from_disparity(disparity: np.ndarray, focal_baseline: float, invalid: float) -> np.ndarray:
    """float32 depth ``f * b / d`` where ``d > 0``, ``invalid`` (NaN or +inf) elsewhere (what the
    writers of synthetic sequences store). Read back through :func:`disparity_from_depth` it gives
    ``d`` to within one float32 step: some float32 disparities have no float32 depth that maps back
    onto them exactly."""
    disparity = np.asarray(disparity, dtype=np.float32)
    depth = np.full(disparity.shape, invalid, np.float32)
    positive = disparity > 0
    depth[positive] = (focal_baseline / disparity[positive].astype(np.float64)).astype(np.float32)
    return depth
