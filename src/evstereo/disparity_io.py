"""Disparity maps as DSEC 16-bit PNGs: ``uint16 = round(disparity * 256)``, 0 = invalid."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from evstereo.errors import EvstereoError
from evstereo.io_utils import atomic_output

DISPARITY_SCALE = 256.0
MAX_DISPARITY_PNG = 65535 / DISPARITY_SCALE


class DisparityFileError(EvstereoError, ValueError):
    """A disparity PNG that is missing, not 16-bit, or of the wrong size."""


def write_disparity_png(path: str | os.PathLike, disparity: np.ndarray) -> Path:
    """Write float disparity (H, W) in pixels as a DSEC PNG, atomically.

    Values <= 0 or non-finite are written as 0 (invalid). Raises instead of clipping when a
    disparity exceeds what 16 bits hold (255.996 px).
    """
    disparity = np.asarray(disparity, dtype=np.float64)
    if disparity.ndim != 2:
        raise DisparityFileError(f"{path}: disparity must be (H, W), got shape {disparity.shape}")
    finite = np.isfinite(disparity)
    too_large = finite & (disparity > MAX_DISPARITY_PNG)
    if too_large.any():
        raise DisparityFileError(
            f"{path}: disparity {disparity[too_large].max():.2f} px exceeds the 16-bit PNG range "
            f"({MAX_DISPARITY_PNG:.3f} px)"
        )
    values = np.where(finite & (disparity > 0), np.rint(disparity * DISPARITY_SCALE), 0).astype(np.uint16)
    path = Path(path)
    with atomic_output(path) as tmp:
        if not cv2.imwrite(str(tmp), values):
            raise OSError(f"{path}: could not write PNG")
    return path


def read_disparity_png(path: str | os.PathLike, expected_shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read a DSEC disparity PNG: float32 (H, W) in pixels, 0 where invalid.

    Raises:
        DisparityFileError: when the file is missing or unreadable, not a single-channel 16-bit PNG,
            or not of ``expected_shape``.
    """
    path = Path(path)
    if not path.is_file():
        raise DisparityFileError(f"{path}: disparity PNG not found")
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise DisparityFileError(f"{path}: not a readable PNG")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise DisparityFileError(
            f"{path}: expected a single-channel 16-bit PNG, got dtype {raw.dtype} with shape {raw.shape}"
        )
    if expected_shape is not None and raw.shape != tuple(expected_shape):
        raise DisparityFileError(
            f"{path}: size {raw.shape[0]}x{raw.shape[1]}, expected {expected_shape[0]}x{expected_shape[1]}"
        )
    return raw.astype(np.float32) / np.float32(DISPARITY_SCALE)
