"""The rectified stereo rig: two identical pinhole event cameras, the right one ``baseline_m`` to the right.

Pixel ``(x, y)`` is the centre of column ``x`` and row ``y``. A point ``(X, Y, Z)`` in left-camera
coordinates projects to ``x_left = f X / Z + cx`` and ``x_right = f (X - b) / Z + cx`` on the same row,
so its disparity is ``d = x_left - x_right = f b / Z`` and its match in the right image is ``x - d``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evstereo.config import dump_yaml
from evstereo.data.layout import CAMERAS
from evstereo.synthetic.sections import RigConfig


@dataclass(frozen=True)
class StereoRig:
    """Size, focal length (pixels) and baseline (metres) of the rectified pair."""

    height: int
    width: int
    focal_px: float
    baseline_m: float

    @classmethod
    def from_config(cls, config: RigConfig) -> StereoRig:
        return cls(int(config.height), int(config.width), float(config.focal_px), float(config.baseline_m))

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0

    @property
    def focal_baseline(self) -> float:
        """``f * b`` in pixel metres: ``d = focal_baseline / Z``."""
        return self.focal_px * self.baseline_m

    def disparity_from_depth(self, depth_m) -> np.ndarray:
        """``f b / Z`` in pixels, float64 of the shape of ``depth_m`` (0 where the depth is infinite)."""
        return self.focal_baseline / np.asarray(depth_m, np.float64)

    def camera_offset(self, camera: str) -> np.ndarray:
        """Centre of ``camera`` in rig (= left camera) coordinates, metres: float64 (3,)."""
        if camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {camera!r}")
        return np.array([self.baseline_m if camera == "right" else 0.0, 0.0, 0.0])

    def normalized_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """Ray directions ``((x - cx) / f, (y - cy) / f, 1)`` of the pixel centres.

        Returns:
            ``xn`` float64 (1, W) and ``yn`` float64 (H, 1), to be broadcast.
        """
        xn = (np.arange(self.width, dtype=np.float64) - self.cx) / self.focal_px
        yn = (np.arange(self.height, dtype=np.float64) - self.cy) / self.focal_px
        return xn[None, :], yn[:, None]

    def project(self, points_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates ``(x, y)`` of points (..., 3) given in a camera's coordinates."""
        z = points_camera[..., 2]
        return (
            self.focal_px * points_camera[..., 0] / z + self.cx,
            self.focal_px * points_camera[..., 1] / z + self.cy,
        )


def cam_to_cam_yaml(rig: StereoRig) -> str:
    """A DSEC ``cam_to_cam.yaml`` describing ``rig``.

    DSEC's cameras are 0 = left event, 1 = left frame, 2 = right frame, 3 = right event. The synthetic
    rig has no frame cameras: cameras 1 and 2 are written as copies of 0 and 3 so that the file has
    every field DSEC's has. Nothing is distorted and every rectifying rotation is the identity.
    ``T_ab`` maps points from camera b to camera a (``X_a = T_ab X_b``), as in DSEC.
    """
    camera_matrix = [rig.focal_px, rig.focal_px, rig.cx, rig.cy]
    resolution = [rig.width, rig.height]
    intrinsics = {}
    for index, (kind, location) in enumerate(
        [("event", "left"), ("frame", "left"), ("frame", "right"), ("event", "right")]
    ):
        intrinsics[f"cam{index}"] = {
            "camera_type": kind,
            "camera_location": location,
            "is_rectified": False,
            "camera_model": "pinhole",
            "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
            "distortion_model": "radtan",
            "resolution": resolution,
            "camera_matrix": camera_matrix,
        }
        intrinsics[f"camRect{index}"] = {
            "camera_type": kind,
            "camera_location": location,
            "is_rectified": True,
            "camera_model": "pinhole",
            "camera_matrix": camera_matrix,
            "resolution": resolution,
        }
    identity = np.eye(4)
    right_from_left = np.eye(4)
    right_from_left[0, 3] = -rig.baseline_m
    extrinsics = {
        "T_10": identity.tolist(),
        "T_21": right_from_left.tolist(),
        "T_32": identity.tolist(),
    }
    for index in range(4):
        extrinsics[f"R_rect{index}"] = np.eye(3).tolist()
    q = np.array(
        [
            [1.0, 0.0, 0.0, -rig.cx],
            [0.0, 1.0, 0.0, -rig.cy],
            [0.0, 0.0, 0.0, rig.focal_px],
            [0.0, 0.0, 1.0 / rig.baseline_m, 0.0],
        ]
    ).tolist()
    document = {
        "intrinsics": intrinsics,
        "extrinsics": extrinsics,
        "disparity_to_depth": {"cams_03": q, "cams_12": q},
    }
    header = (
        "# Synthetic rectified stereo rig written by evstereo.synthetic (DSEC cam_to_cam.yaml layout).\n"
        "# Cameras 1 and 2 (frame cameras in DSEC) are copies of the event cameras 0 and 3.\n"
    )
    return header + dump_yaml(document)
