"""Stereo calibration from DSEC's ``cam_to_cam.yaml``: intrinsics, rectification, disparity to depth.

DSEC numbers its cameras 0 = left event, 1 = left frame, 2 = right frame, 3 = right event. The
rectified pair of event cameras is (0, 3); ``disparity_to_depth.cams_03`` is its 4x4 matrix Q, with
``Q[2, 3]`` the rectified focal length in pixels and ``Q[3, 2]`` the inverse baseline in 1/m, so
``Z = Q[2, 3] / (Q[3, 2] * d)`` (for the shared file: ``Z = 349.54 / d`` metres).

Every number is checked as it is read, naming the file and the field: matrices must hold finite
numbers, focal lengths (``fx``, ``fy`` of every camera matrix, ``Q[2, 3]``) and the baseline must
be finite and positive, resolutions whole numbers from 1 to
:data:`~evstereo.limits.MAX_IMAGE_SIDE`, the distortion model ``radtan`` (when given) with 4 or 5
coefficients within :data:`MAX_DISTORTION_COEFFICIENT`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from evstereo.config import parse_yaml, quoted, yaml_problem
from evstereo.errors import EvstereoError, InvalidArgumentError
from evstereo.io_utils import check_input_file
from evstereo.limits import MAX_IMAGE_SIDE

CAMERA_PAIRS = {"event": ("cam0", "cam3", "cams_03"), "frame": ("cam1", "cam2", "cams_12")}
#: The one distortion model the rectification implements (Kalibr's name for OpenCV's plumb bob).
DISTORTION_MODEL = "radtan"
#: The largest magnitude a distortion coefficient may have (DSEC's are below 0.1).
MAX_DISTORTION_COEFFICIENT = 100.0


class CalibrationError(EvstereoError, ValueError):
    """A calibration file that lacks a field or holds an impossible value."""


@dataclass(frozen=True)
class CameraCalibration:
    """One camera: raw intrinsics and distortion, and its rectifying rotation and projection.

    Attributes:
        camera_matrix: (3, 3) raw intrinsics K.
        distortion: (4,) or (5,) radial-tangential coefficients (k1, k2, p1, p2[, k3]).
        rect_rotation: (3, 3) R_rect, raw camera frame to rectified frame.
        rect_camera_matrix: (3, 3) K of the rectified camera.
        height, width: raw resolution.
        rect_height, rect_width: rectified resolution.
    """

    camera_matrix: np.ndarray
    distortion: np.ndarray
    rect_rotation: np.ndarray
    rect_camera_matrix: np.ndarray
    height: int
    width: int
    rect_height: int
    rect_width: int


@dataclass(frozen=True)
class StereoCalibration:
    """A rectified stereo pair.

    Attributes:
        left, right: per-camera calibration.
        Q: (4, 4) disparity-to-depth matrix (OpenCV convention).
        source: the file it was read from.
    """

    left: CameraCalibration
    right: CameraCalibration
    Q: np.ndarray
    source: str = ""

    @property
    def focal_px(self) -> float:
        """Rectified focal length in pixels."""
        return float(self.Q[2, 3])

    @property
    def baseline_m(self) -> float:
        """Distance between the two rectified optical centres, metres."""
        return float(1.0 / self.Q[3, 2])

    @property
    def focal_baseline(self) -> float:
        """f * b in pixel metres: depth Z = focal_baseline / disparity."""
        return self.focal_px * self.baseline_m

    def depth_from_disparity(self, disparity: np.ndarray) -> np.ndarray:
        """Depth in metres, float32 of the same shape; 0 where ``disparity <= 0`` (no estimate)."""
        disparity = np.asarray(disparity, dtype=np.float64)
        depth = np.zeros(disparity.shape, np.float64)
        positive = disparity > 0
        depth[positive] = self.focal_baseline / disparity[positive]
        return depth.astype(np.float32)

    @classmethod
    def from_dsec_yaml(cls, path: str | os.PathLike, cameras: str = "event") -> StereoCalibration:
        """Read a DSEC ``cam_to_cam.yaml``.

        Args:
            path: the file.
            cameras: ``"event"`` (cameras 0 and 3) or ``"frame"`` (1 and 2).
        """
        if cameras not in CAMERA_PAIRS:
            raise InvalidArgumentError(f"cameras must be one of {sorted(CAMERA_PAIRS)}, got {cameras!r}")
        path = check_input_file(path, "calibration file", CalibrationError)
        try:
            data = parse_yaml(path.read_text(), aliases=True)
        except yaml.YAMLError as exc:  # a key given twice, an alias bomb: said as for a config file
            raise CalibrationError(f"{path}: not valid YAML ({yaml_problem(exc)})") from None
        except UnicodeDecodeError:
            raise CalibrationError(f"{path}: not valid YAML: not UTF-8 text (a binary file?)") from None
        except RecursionError:
            raise CalibrationError(f"{path}: not valid YAML: nested too deeply") from None
        if not isinstance(data, dict):
            raise CalibrationError(f"{path}: not a DSEC cam_to_cam.yaml (no fields at the top level)")
        left_name, right_name, q_name = CAMERA_PAIRS[cameras]
        q = _matrix(data, ("disparity_to_depth", q_name), (4, 4), path)
        focal, inverse_baseline = q[2, 3], q[3, 2]
        if not (np.isfinite(focal) and focal > 0 and np.isfinite(inverse_baseline) and inverse_baseline > 0):
            raise CalibrationError(
                f"{path}: disparity_to_depth.{q_name} has focal {focal} px and 1/baseline {inverse_baseline} 1/m; "
                "both must be finite and positive"
            )
        left = _camera(data, left_name, path)
        right = _camera(data, right_name, path)
        return cls(left, right, q, str(path))


def _get(data: dict, keys: tuple, path: Path):
    node = data
    for i, key in enumerate(keys):
        if not isinstance(node, dict) or key not in node:
            raise CalibrationError(f"{path}: missing field {'.'.join(keys[: i + 1])!r}")
        node = node[key]
    return node


def _numbers(data: dict, keys: tuple, path: Path) -> np.ndarray:
    """The field ``keys`` as finite float64 numbers, or a :class:`CalibrationError` naming it."""
    field = ".".join(keys)
    raw = _get(data, keys, path)
    try:
        if any(isinstance(v, (str, bytes, bool)) for v in np.ravel(np.asarray(raw, dtype=object))):
            raise TypeError("holds a string or a boolean")
        value = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise CalibrationError(f"{path}: field {field!r} must hold numbers only ({exc})") from None
    if not np.isfinite(value).all():
        raise CalibrationError(
            f"{path}: field {field!r} holds a value that is NaN or infinite: {value.tolist()}"
        )
    return value


def _matrix(data: dict, keys: tuple, shape: tuple, path: Path) -> np.ndarray:
    value = _numbers(data, keys, path)
    if value.shape != shape:
        raise CalibrationError(f"{path}: field {'.'.join(keys)!r} has shape {value.shape}, expected {shape}")
    return value


def _intrinsics_matrix(data: dict, keys: tuple, path: Path) -> np.ndarray:
    values = _numbers(data, keys, path)
    if values.shape != (4,):
        raise CalibrationError(f"{path}: field {'.'.join(keys)!r} must be [fx, fy, cx, cy]")
    fx, fy, cx, cy = values
    if not (fx > 0 and fy > 0):
        raise CalibrationError(
            f"{path}: field {'.'.join(keys)!r} has focal lengths fx={fx}, fy={fy}; both must be positive"
        )
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def _resolution(data: dict, keys: tuple, path: Path) -> tuple[int, int]:
    values = _numbers(data, keys, path)
    if values.shape != (2,) or not all(v.is_integer() and 1 <= v <= MAX_IMAGE_SIDE for v in values.tolist()):
        raise CalibrationError(
            f"{path}: field {'.'.join(keys)!r} must be [width, height], whole numbers from 1 to "
            f"{MAX_IMAGE_SIDE}, got {values.tolist()}"
        )
    width, height = (int(v) for v in values)
    return height, width


def _distortion(data: dict, name: str, path: Path) -> np.ndarray:
    """The camera's radial-tangential coefficients (k1, k2, p1, p2[, k3]); a ``distortion_model``
    other than ``radtan`` (the one OpenCV's ``undistortPoints`` applies) is refused, as are
    coefficients no lens has (a wrong map, not an error message, would follow)."""
    camera = _get(data, ("intrinsics", name), path)
    model = camera.get("distortion_model", DISTORTION_MODEL) if isinstance(camera, dict) else DISTORTION_MODEL
    if model != DISTORTION_MODEL:
        raise CalibrationError(
            f"{path}: field 'intrinsics.{name}.distortion_model' is {quoted(model)}; only "
            f"'{DISTORTION_MODEL}' (radial-tangential, as OpenCV applies it) is implemented"
        )
    keys = ("intrinsics", name, "distortion_coeffs")
    coefficients = _numbers(data, keys, path)
    if coefficients.shape not in ((4,), (5,)):
        raise CalibrationError(
            f"{path}: field {'.'.join(keys)!r} must be [k1, k2, p1, p2] or [k1, k2, p1, p2, k3], "
            f"got {coefficients.size} value(s)"
        )
    if np.abs(coefficients).max() > MAX_DISTORTION_COEFFICIENT:
        raise CalibrationError(
            f"{path}: field {'.'.join(keys)!r} holds {coefficients.tolist()}: a coefficient beyond "
            f"+-{MAX_DISTORTION_COEFFICIENT:g} is no lens's (real ones are a few tenths)"
        )
    return coefficients


def _camera(data: dict, name: str, path: Path) -> CameraCalibration:
    index = name[-1]
    rect = f"camRect{index}"
    distortion = _distortion(data, name, path)
    height, width = _resolution(data, ("intrinsics", name, "resolution"), path)
    rect_height, rect_width = _resolution(data, ("intrinsics", rect, "resolution"), path)
    return CameraCalibration(
        camera_matrix=_intrinsics_matrix(data, ("intrinsics", name, "camera_matrix"), path),
        distortion=distortion,
        rect_rotation=_matrix(data, ("extrinsics", f"R_rect{index}"), (3, 3), path),
        rect_camera_matrix=_intrinsics_matrix(data, ("intrinsics", rect, "camera_matrix"), path),
        height=height,
        width=width,
        rect_height=rect_height,
        rect_width=rect_width,
    )
