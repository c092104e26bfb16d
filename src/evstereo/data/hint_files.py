"""Hints read from files: a folder of per-frame disparity or depth maps, and LiDAR points.

**A hint folder** (``--hints DIR``) holds one file per hinted frame, named by the frame's
timestamp in microseconds or by its DSEC file index (six digits), in ``DIR`` or, for a data set
of several sequences, in ``DIR/SEQUENCE/``:

* ``NAME.png``: a disparity PNG in the DSEC format (uint16, disparity * 256, 0 = no hint);
* ``NAME.npy``: a float depth map in metres (0 = no hint), turned into disparity with the rig's
  ``f * b`` (its calibration's focal length times baseline).

Hints have confidence 1. Frames without a file get no hints. Every file is read and checked when
the folder is opened, before any work: a file that names no frame, of another size, holding
NaN, negative values or disparities beyond the model's range, is refused in one line naming it.

**LiDAR points** (``--lidar PATH``): ``.npy`` arrays (N, 3) of float points in metres in the LiDAR's
frame: one file for every frame (a static rig), or a folder of per-frame files named as above. They
are moved into the rectified left event camera with DSEC's calibration (``cam_to_lidar.yaml``'s
``T_lidar_camRect1`` beside ``cam_to_cam.yaml``'s ``T_10``, ``R_rect0`` and ``R_rect1``) and projected
through its rectified camera matrix; the nearest point wins a pixel. Points behind the camera or
outside the image are dropped (a LiDAR sees all around) and counted; a scan none of whose points
lands in the image is refused.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from evstereo.calibration import StereoCalibration
from evstereo.config import parse_yaml, yaml_problem
from evstereo.data.hints import HintError, HintMaps, HintRequest, check_hint_maps
from evstereo.disparity_io import DisparityFileError, read_disparity_png
from evstereo.io_utils import check_input_file
from evstereo.limits import MAX_CALIBRATION_BYTES

logger = logging.getLogger(__name__)

#: The most files a hint folder or LiDAR folder may hold.
MAX_HINT_FILES = 1_000_000
#: The most points of one LiDAR scan (a 128-beam LiDAR gives about 260,000 per turn).
MAX_LIDAR_POINTS = 10_000_000
_NAME = re.compile(r"^(\d{1,20})\.(png|npy)$")


@dataclass(frozen=True)
class HintFrame:
    """A frame hints may be given for: its sequence, time and DSEC file index."""

    sequence: str
    timestamp_us: int
    file_index: int


def _hint_files(folder: Path, frames: list[HintFrame], suffixes: tuple[str, ...], what: str) -> dict:
    """``(sequence, timestamp) -> path`` of every file of ``folder`` (or of its ``SEQUENCE``
    subfolders), refusing files that name no frame."""
    if not folder.is_dir():
        raise HintError(f"{what} {folder}: no such folder")
    sequences = sorted({f.sequence for f in frames})
    nested = [name for name in sequences if (folder / name).is_dir()]
    if not nested and len(sequences) > 1:
        raise HintError(
            f"{what} {folder}: the frames are of {len(sequences)} sequences; put each one's files in "
            f"{folder}/SEQUENCE/ (e.g. {folder / sequences[0]})"
        )
    groups = [(folder / name, [f for f in frames if f.sequence == name]) for name in nested]
    found: dict[tuple[str, int], Path] = {}
    count = 0
    for place, members in groups or [(folder, frames)]:
        by_time = {f.timestamp_us: f for f in members}
        by_index = {f.file_index: f for f in members}
        for path in sorted(place.iterdir()):
            if place == folder and path.name in nested:
                continue
            count += 1
            if count > MAX_HINT_FILES:
                raise HintError(f"{what} {folder}: more than {MAX_HINT_FILES:,} files")
            match = _NAME.match(path.name)
            if match is None or path.suffix not in suffixes or not path.is_file():
                raise HintError(
                    f"{path}: not a hint file (expected TIMESTAMP_US or a six-digit file index, "
                    f"then {' or '.join(suffixes)})"
                )
            number = int(match.group(1))
            frame = by_time.get(number) or (by_index.get(number) if len(match.group(1)) == 6 else None)
            if frame is None:
                raise HintError(f"{path}: names no frame (none at {number} us, nor of file index {number})")
            key = (frame.sequence, frame.timestamp_us)
            if key in found:
                raise HintError(f"{path}: a second hint file for the frame of {found[key]}")
            found[key] = path
    return found


def _read_npy(path: Path, what: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A float64 array from ``path`` whose header says numbers of ``shape`` (None: any length),
    checked before the data is read."""
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError) as error:
        raise HintError(f"{path}: not a readable .npy array ({error})") from None
    if not isinstance(array, np.ndarray) or array.dtype.kind not in "fiu":
        raise HintError(f"{path}: {what} must be a numeric .npy array")
    if len(array.shape) != len(shape) or any(
        want not in (None, got) for want, got in zip(shape, array.shape)
    ):
        expected = " x ".join("N" if n is None else str(n) for n in shape)
        raise HintError(f"{path}: {what} of shape {array.shape}, expected {expected}")
    return np.asarray(array, dtype=np.float64)


class HintFolder:
    """The hint source of a folder of per-frame files (see the module docstring).

    Args:
        folder: the folder.
        frames: the frames the files may name.
        height, width: the frame size.
        max_disparity: the model's range.
        focal_baseline: the rig's ``f * b`` (pixel metres), for depth ``.npy`` files; None: refuse them.
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        frames: list[HintFrame],
        height: int,
        width: int,
        max_disparity: float,
        focal_baseline: float | None = None,
    ):
        self.folder = Path(folder)
        self.height, self.width, self.max_disparity = height, width, float(max_disparity)
        self.focal_baseline = focal_baseline
        self.paths = _hint_files(self.folder, frames, (".png", ".npy"), "--hints")
        self.hints = {key: self._read(path) for key, path in self.paths.items()}
        logger.info("hints for %d of %d frames from %s", len(self.hints), len(frames), self.folder)

    def _read(self, path: Path) -> HintMaps:
        if path.suffix == ".png":
            try:
                disparity = read_disparity_png(path, (self.height, self.width))
            except DisparityFileError as error:
                raise HintError(str(error)) from None
        else:
            if self.focal_baseline is None:
                raise HintError(
                    f"{path}: depth .npy hints need the rig's calibration (its focal length and baseline)"
                )
            depth = _read_npy(path, "a depth map", (self.height, self.width))
            if not np.isfinite(depth).all():
                raise HintError(f"{path}: {np.count_nonzero(~np.isfinite(depth))} depths are NaN or infinite")
            if depth.min() < 0:
                raise HintError(f"{path}: negative depth {depth.min():g} m")
            disparity = np.where(depth > 0, self.focal_baseline / np.maximum(depth, 1e-12), 0).astype(
                np.float32
            )
        hints = HintMaps.from_sparse(disparity)
        return check_hint_maps(hints, self.height, self.width, self.max_disparity, str(path))

    def __call__(self, request: HintRequest, generator: torch.Generator | None = None) -> HintMaps:
        hints = self.hints.get((request.sequence, request.timestamp_us))
        return hints if hints is not None else HintMaps.empty(request.height, request.width)

    def describe(self) -> str:
        return f"hint files of {self.folder} ({len(self.hints)} frames)"


def lidar_transform(calibration_file: str | os.PathLike) -> np.ndarray:
    """The 4x4 transform from the LiDAR's frame to the rectified left event camera (DSEC's camera 0)
    from ``cam_to_cam.yaml`` and the ``cam_to_lidar.yaml`` beside it.

    Raises:
        HintError: a missing file or field, or a matrix that is not a rigid transform.
    """
    camera_file = Path(calibration_file)
    lidar_file = camera_file.with_name("cam_to_lidar.yaml")
    if not lidar_file.is_file():
        raise HintError(
            f"{lidar_file}: not found; LiDAR hints need the LiDAR's extrinsics (DSEC's cam_to_lidar.yaml "
            f"with T_lidar_camRect1) beside {camera_file.name}"
        )
    lidar_from_rect1 = _matrix(lidar_file, ("T_lidar_camRect1",), 4)
    cameras = _yaml_document(camera_file)
    cam1_from_cam0 = _matrix(camera_file, ("extrinsics", "T_10"), 4, cameras)
    rect0 = np.eye(4)
    rect0[:3, :3] = _matrix(camera_file, ("extrinsics", "R_rect0"), 3, cameras)
    rect1 = np.eye(4)
    rect1[:3, :3] = _matrix(camera_file, ("extrinsics", "R_rect1"), 3, cameras)
    for name, matrix in (("T_lidar_camRect1", lidar_from_rect1), ("T_10", cam1_from_cam0)):
        rotation = matrix[:3, :3]
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-3) or not np.allclose(
            matrix[3], [0, 0, 0, 1]
        ):
            raise HintError(
                f"{lidar_file if name.startswith('T_lidar') else camera_file}: {name} is not a rigid transform"
            )
    # LiDAR -> camRect1 -> cam1 -> cam0 -> camRect0
    return rect0 @ np.linalg.inv(cam1_from_cam0) @ rect1.T @ np.linalg.inv(lidar_from_rect1)


def _yaml_document(path: Path):
    """A calibration file's YAML, its aliases bounded as every calibration's (:func:`parse_yaml`)."""
    check_input_file(path, "calibration file", HintError, MAX_CALIBRATION_BYTES)
    try:
        return parse_yaml(path.read_text(), aliases=True)
    except yaml.YAMLError as error:
        raise HintError(f"{path}: not valid YAML ({yaml_problem(error)})") from None
    except (UnicodeDecodeError, RecursionError) as error:
        raise HintError(f"{path}: not valid YAML ({type(error).__name__})") from None


def _matrix(path: Path, keys: tuple[str, ...], size: int, data: dict | None = None) -> np.ndarray:
    node = _yaml_document(path) if data is None else data
    for i, key in enumerate(keys):
        if not isinstance(node, dict) or key not in node:
            raise HintError(f"{path}: missing field {'.'.join(keys[: i + 1])!r}")
        node = node[key]
    try:
        matrix = np.asarray(node, dtype=np.float64)
    except (TypeError, ValueError):
        raise HintError(f"{path}: {'.'.join(keys)} is not a matrix of numbers") from None
    if matrix.shape != (size, size) or not np.isfinite(matrix).all():
        raise HintError(
            f"{path}: {'.'.join(keys)} must be a finite {size}x{size} matrix, got shape {matrix.shape}"
        )
    return matrix


def project_points(
    points: np.ndarray, transform: np.ndarray, calibration: StereoCalibration, max_disparity: float, what: str
) -> HintMaps:
    """Hints (H, W) of LiDAR ``points`` (N, 3) metres: moved by ``transform`` (4, 4) into the
    rectified left camera, projected by its camera matrix, disparity ``f * b / Z``; the nearest
    point of each pixel wins. Points behind the camera, outside the image or beyond
    ``max_disparity`` are dropped and counted in the log.

    Raises:
        HintError: points that are not (N, 3) finite numbers, or none landing in the image.
    """
    if points.ndim != 2 or points.shape[1] != 3:
        raise HintError(f"{what}: LiDAR points must be an (N, 3) array, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise HintError(
            f"{what}: {np.count_nonzero(~np.isfinite(points).all(axis=1))} points are NaN or infinite"
        )
    height, width = calibration.left.rect_height, calibration.left.rect_width
    camera = transform[:3, :3] @ points.T + transform[:3, 3:4]
    depth = camera[2]
    in_front = depth > 1e-6
    matrix = calibration.left.rect_camera_matrix
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.rint(matrix[0, 0] * camera[0] / depth + matrix[0, 2])
        v = np.rint(matrix[1, 1] * camera[1] / depth + matrix[1, 2])
        disparity = calibration.focal_baseline / depth
    inside = in_front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    in_range = inside & (disparity <= max_disparity)
    if not in_range.any():
        raise HintError(
            f"{what}: none of its {len(points)} LiDAR points lands in the {height}x{width} image in front of "
            f"the camera within the model's range ({np.count_nonzero(~in_front)} are behind it): a wrong "
            "calibration or another sensor's points?"
        )
    logger.info(
        "%s: %d LiDAR points in the image, %d behind the camera, %d outside the image, %d beyond the range",
        what,
        int(in_range.sum()),
        int((~in_front).sum()),
        int((in_front & ~inside).sum()),
        int((inside & ~in_range).sum()),
    )
    flat = (v[in_range] * width + u[in_range]).astype(np.int64)
    values = disparity[in_range]
    order = np.argsort(values)  # the nearest (largest disparity) is written last and wins
    hints = HintMaps.empty(height, width)
    hints.disparity.reshape(-1)[flat[order]] = values[order]
    hints.confidence.reshape(-1)[flat[order]] = 1.0
    return hints


class LidarHints:
    """The hint source of LiDAR scans (see the module docstring): one ``.npy`` for every frame or
    a folder of per-frame files; every scan is read and projected when opened."""

    def __init__(
        self,
        path: str | os.PathLike,
        frames: list[HintFrame],
        calibration_file: str | os.PathLike,
        max_disparity: float,
    ):
        self.path = Path(path)
        calibration = StereoCalibration.from_dsec_yaml(calibration_file)
        transform = lidar_transform(calibration_file)
        if self.path.is_dir():
            files = _hint_files(self.path, frames, (".npy",), "--lidar")
        elif self.path.is_file():
            files = {(f.sequence, f.timestamp_us): self.path for f in frames}
        else:
            raise HintError(f"--lidar {self.path}: no such file or folder")
        projected: dict[Path, HintMaps] = {}
        self.hints = {}
        for key, file in files.items():
            if file not in projected:
                points = _read_points(file)
                projected[file] = project_points(points, transform, calibration, max_disparity, str(file))
            self.hints[key] = projected[file]

    def __call__(self, request: HintRequest, generator: torch.Generator | None = None) -> HintMaps:
        hints = self.hints.get((request.sequence, request.timestamp_us))
        if hints is not None and hints.disparity.shape != (request.height, request.width):
            raise HintError(
                f"--lidar {self.path}: the calibration's rectified image is {hints.disparity.shape[0]}x"
                f"{hints.disparity.shape[1]}, the frames are {request.height}x{request.width}"
            )
        return hints if hints is not None else HintMaps.empty(request.height, request.width)

    def describe(self) -> str:
        return f"LiDAR points of {self.path} ({len(self.hints)} frames)"


def _read_points(path: Path) -> np.ndarray:
    try:
        header = np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError) as error:
        raise HintError(f"{path}: not a readable .npy array ({error})") from None
    if isinstance(header, np.ndarray) and header.ndim == 2 and header.shape[0] > MAX_LIDAR_POINTS:
        raise HintError(f"{path}: {header.shape[0]:,} points, more than the {MAX_LIDAR_POINTS:,} of one scan")
    return _read_npy(path, "LiDAR points", (None, 3))
