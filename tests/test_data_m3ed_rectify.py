"""M3ED's stereoRectify path on a real distorted calibration: DSEC's event cameras (cam0, cam3 of
``cam_to_cam.yaml``, radtan, about 1 degree apart) written as an M3ED ``calib/`` group.

Checked against the geometry, not against OpenCV run again: a 3-D point seen by both raw cameras
lands on one row of the rectified pair at the disparity ``f * b / Z`` of its rectified depth, and a
depth map of a plane becomes a disparity map whose every pixel lies back on that plane.
"""

from __future__ import annotations

import cv2
import h5py
import numpy as np
import pytest
import yaml

from evstereo.data import m3ed
from evstereo.events import Events

PLANE_DEPTH_M = 6.0


@pytest.fixture(scope="module")
def dsec_rig(shared_data):
    document = yaml.safe_load((shared_data / "dsec_calibration" / "cam_to_cam.yaml").read_text())
    intrinsics, extrinsics = document["intrinsics"], document["extrinsics"]
    right_from_left = (
        np.asarray(extrinsics["T_32"]) @ np.asarray(extrinsics["T_21"]) @ np.asarray(extrinsics["T_10"])
    )
    cameras = {}
    for camera, key in (("left", "cam0"), ("right", "cam3")):
        fx, fy, cx, cy = intrinsics[key]["camera_matrix"]
        cameras[camera] = {
            "K": np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]),
            "D": np.asarray(intrinsics[key]["distortion_coeffs"], np.float64),
            "intrinsics": np.array([fx, fy, cx, cy]),
            "resolution": np.asarray(intrinsics[key]["resolution"]),
        }
    return cameras, right_from_left


@pytest.fixture(scope="module")
def distorted_sequence(dsec_rig, tmp_path_factory):
    """An M3ED-layout sequence of 480x640 with the DSEC rig's calibration and a plane's depth."""
    cameras, right_from_left = dsec_rig
    width, height = (int(v) for v in cameras["left"]["resolution"])
    rng = np.random.default_rng(0)
    n = 20_000
    t = np.sort(rng.integers(0, 200_000, n)).astype(np.int64)
    events = {
        c: Events.from_arrays(
            rng.integers(0, width, n), rng.integers(0, height, n), t, rng.integers(0, 2, n), height, width
        )
        for c in m3ed.CAMERAS
    }
    root = tmp_path_factory.mktemp("m3ed_distorted")
    name = "car_urban_day_rig"
    m3ed.write_sequence(
        root, name, events, np.array([100_000]), np.zeros((1, height, width), np.float32), 500.0, 0.5
    )
    transforms = {"left": np.eye(4), "right": np.linalg.inv(right_from_left)}
    with h5py.File(m3ed.data_path(root, name), "a") as f:
        for camera in m3ed.CAMERAS:
            calib = f[m3ed.CALIB_GROUP.format(camera=camera)]
            calib["distortion_coeffs"][...] = cameras[camera]["D"]
            calib["intrinsics"][...] = cameras[camera]["intrinsics"]
            calib["T_to_prophesee_left"][...] = transforms[camera]
    # the depth (Z in the left camera's frame) of the plane Z = PLANE_DEPTH_M, at every raw left pixel
    with h5py.File(m3ed.depth_path(root, name), "a") as f:
        f[m3ed.DEPTH_FIELD][0] = np.full((height, width), PLANE_DEPTH_M, np.float32)
    return m3ed.M3edSequence(root, "train", name), cameras, right_from_left


def _sample(map_: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear sample of an (H, W, 2) map at raw pixels (u, v)."""
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    a, b = (u - u0)[:, None], (v - v0)[:, None]
    return (
        map_[v0, u0] * (1 - a) * (1 - b)
        + map_[v0, u0 + 1] * a * (1 - b)
        + map_[v0 + 1, u0] * (1 - a) * b
        + map_[v0 + 1, u0 + 1] * a * b
    )


def test_the_calibration_is_rectified_not_taken_as_it_is(distorted_sequence):
    sequence, _, right_from_left = distorted_sequence
    rectification = sequence.rectification
    assert not rectification.identity and sequence.source.rectification.startswith("stereoRectify")
    # the baseline is the rig's (4.6 cm), the focal length near the raw one
    assert rectification.baseline_m == pytest.approx(np.linalg.norm(right_from_left[:3, 3]), rel=1e-9)
    assert 500 < rectification.focal_px < 620


def test_a_point_lands_on_one_row_at_its_disparity(distorted_sequence):
    sequence, cameras, right_from_left = distorted_sequence
    rectification = sequence.rectification
    rng = np.random.default_rng(1)
    z = rng.uniform(2.0, 30.0, 400)
    left_pixels = np.column_stack([rng.uniform(100, 540, 400), rng.uniform(80, 400, 400)])
    rays = cv2.undistortPoints(
        left_pixels.reshape(-1, 1, 2), cameras["left"]["K"], cameras["left"]["D"]
    ).reshape(-1, 2)
    points = np.column_stack([rays * z[:, None], z])
    rotation, translation = right_from_left[:3, :3], right_from_left[:3, 3]
    right_pixels, _ = cv2.projectPoints(
        points, cv2.Rodrigues(rotation)[0], translation, cameras["right"]["K"], cameras["right"]["D"]
    )
    right_pixels = right_pixels.reshape(-1, 2)
    inside = (
        (right_pixels[:, 0] > 1)
        & (right_pixels[:, 0] < 638)
        & (right_pixels[:, 1] > 1)
        & (right_pixels[:, 1] < 478)
    )
    assert inside.mean() > 0.9
    left_rect = _sample(rectification.maps["left"], *left_pixels[inside].T)
    right_rect = _sample(rectification.maps["right"], *right_pixels[inside].T)
    # one row: the rows agree to the maps' interpolation error, far below a pixel
    np.testing.assert_allclose(left_rect[:, 1], right_rect[:, 1], atol=0.02)
    rectified_z = (points[inside] @ rectification.rotation.T)[:, 2]
    disparity = left_rect[:, 0] - right_rect[:, 0]
    np.testing.assert_allclose(disparity, rectification.focal_baseline / rectified_z, atol=0.02)


def test_a_planes_depth_becomes_disparity_lying_on_the_plane(distorted_sequence):
    sequence, _, _ = distorted_sequence
    rectification = sequence.rectification
    disparity = sequence.disparity(0)
    assert disparity.shape == (480, 640) and disparity.dtype == np.float32
    # each raw pixel's point is moved to its nearest rectified pixel, none filled in: the rectified
    # image is zoomed (alpha 0), so a dense map leaves about one pixel in ten empty (89 % here)
    assert (disparity[40:-40, 40:-40] > 0).mean() > 0.85
    v, u = np.nonzero(disparity)
    z = rectification.focal_baseline / disparity[v, u].astype(np.float64)
    p = rectification.projection
    rectified = np.column_stack([(u - p[0, 2]) * z / p[0, 0], (v - p[1, 2]) * z / p[1, 1], z])
    left = rectified @ rectification.rotation  # back into the left camera's frame
    # within the rounding of a point to its pixel (half a pixel across a plane tilted by the rotation)
    np.testing.assert_allclose(left[:, 2], PLANE_DEPTH_M, rtol=5e-3)
    assert np.median(disparity[v, u]) == pytest.approx(rectification.focal_baseline / PLANE_DEPTH_M, rel=0.02)
