"""``predict --video`` and ``--pointcloud``: videos, PLY point clouds, the frame pictures, bad input."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from evstereo.calibration import StereoCalibration
from evstereo.cli import main
from evstereo.pointcloud import disparity_points, write_ply
from evstereo.video import VideoError, VideoFile, check_codec
from evstereo.views import prediction_view

plyfile = pytest.importorskip("plyfile", reason="plyfile (a dev dependency) reads the PLY files back")


def read_video(path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    return frames


def test_a_video_holds_every_frame_at_the_first_frames_size_padded_to_even_sides(tmp_path):
    path = tmp_path / "v.mp4"
    with VideoFile(path, 10.0) as video:
        for level in range(7):
            video.write(np.full((51, 81, 3), 30 * level, np.uint8))
    frames = read_video(path)
    assert len(frames) == 7 and frames[0].shape == (52, 82, 3)
    assert abs(int(frames[3][20, 40, 0]) - 90) <= 6  # lossy, but the grey level survives
    assert sorted(os.listdir(tmp_path)) == ["v.mp4"]


def test_a_video_that_fails_half_way_leaves_no_file_behind(tmp_path):
    path = tmp_path / "v.mp4"
    with pytest.raises(VideoError, match="frame 2 is 40x30, the first was 64x48"):
        with VideoFile(path, 10.0) as video:
            video.write(np.zeros((48, 64, 3), np.uint8))
            video.write(np.zeros((48, 64, 3), np.uint8))
            video.write(np.zeros((30, 40, 3), np.uint8))
    with pytest.raises(VideoError, match="no frame to write"):
        with VideoFile(path, 10.0):
            pass
    assert os.listdir(tmp_path) == []


def test_points_are_the_q_matrix_of_each_pixel_within_the_depth_range():
    # f = 100 px, baseline 0.5 m, principal point (2, 1): Z = 50 / d, X = (u - 2) Z / 100, Y = (v - 1) Z / 100.
    q = np.array([[1, 0, 0, -2.0], [0, 1, 0, -1.0], [0, 0, 0, 100.0], [0, 0, 2.0, 0]])
    disparity = np.zeros((3, 5), np.float32)
    disparity[0, 4] = 10.0  # Z 5 m
    disparity[2, 0] = 50.0  # Z 1 m: nearer than the range
    disparity[1, 2] = 2.0  # Z 25 m
    points, pixels = disparity_points(disparity, q, (2.0, 30.0))
    assert pixels.tolist() == [4, 7]
    np.testing.assert_allclose(points, [[2 * 5 / 100, -5 / 100, 5.0], [0.0, 0.0, 25.0]], rtol=1e-6)


def test_a_ply_file_loads_in_plyfile_with_its_points_colours_and_comments(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3)).astype(np.float32)
    colours = rng.integers(0, 256, (50, 3)).astype(np.uint8)
    path = write_ply(tmp_path / "c.ply", points, colours, ["frame 3", "metres"])
    data = plyfile.PlyData.read(str(path))
    vertex = data["vertex"]
    assert data.comments == ["frame 3", "metres"] and vertex.count == 50
    np.testing.assert_array_equal(np.stack([vertex[a] for a in "xyz"], 1), points)
    np.testing.assert_array_equal(np.stack([vertex[c] for c in ("red", "green", "blue")], 1), colours)


def test_the_frame_picture_shows_events_disparity_and_depth_side_by_side():
    polarity = np.zeros((48, 64), np.int8)
    polarity[10, 10], polarity[20, 20] = 1, -1
    disparity = np.full((48, 64), 8.0, np.float32)
    depth = np.full((48, 64), 10.0, np.float32)
    depth[0, 0] = 0.0
    picture = prediction_view(polarity, disparity, 16.0, depth, (5.0, 20.0), "frame 0")
    alone = prediction_view(None, disparity, 16.0)
    assert picture.dtype == np.uint8 and picture.shape[0] == alone.shape[0] > 48
    assert picture.shape[1] > 3 * 64 > alone.shape[1] > 64  # events, disparity + bar, depth + bar
    assert len({tuple(c) for c in picture.reshape(-1, 3)}) > 20  # colours and colour bars


# -- predict on the real Gen3 recording ------------------------------------------------------------


@pytest.mark.slow
def test_predict_writes_a_video_and_point_clouds_of_the_real_gen3_recording(shared_data, tmp_path, capsys):
    events = shared_data / "real_gen3_vga" / "events.h5"
    calibration = shared_data / "dsec_calibration" / "cam_to_cam.yaml"
    video = tmp_path / "depth.mp4"
    args = ["predict", "small-synthetic", str(events), str(events), "--calibration", str(calibration)]
    args += ["--rate", "50", "--out", str(tmp_path / "pred"), "--video", str(video), "--pointcloud"]
    args += ["--pointcloud-every", "2", "--quiet"]
    assert main(args) == 0
    assert f"video: {video}" in capsys.readouterr().out
    stamps = (tmp_path / "pred" / "timestamps.csv").read_text().splitlines()[1:]
    frames = read_video(video)
    assert len(frames) == len(stamps) >= 3
    height, width = frames[0].shape[:2]
    assert height > 480 and width > 3 * 640  # three 480x640 panels, titles and colour bars
    clouds = sorted((tmp_path / "pred" / "pointcloud").glob("*.ply"))
    assert [p.stem for p in clouds] == [f"{i:06d}" for i in range(0, len(stamps), 2)]
    focal_baseline = StereoCalibration.from_dsec_yaml(calibration).focal_baseline  # 349.5 px m
    near, far = focal_baseline / 48, focal_baseline / 4  # small-synthetic's largest disparity: 48 px
    for cloud in clouds:
        vertex = plyfile.PlyData.read(str(cloud))["vertex"]
        z = np.asarray(vertex["z"])
        assert vertex.count > 1_000 and near - 1e-3 <= z.min() and z.max() <= far + 1e-3
        # x spans about the field of view: |x| <= z * (half the width) / f.
        assert np.all(np.abs(np.asarray(vertex["x"])) <= z * 340 / 583 + 0.01)


# -- bad input ----------------------------------------------------------------------------------------


def predict_args(tmp_path, *extra) -> list[str]:
    events = str(tmp_path / "no_events_needed.h5")  # refused before any file is read
    return ["predict", "small-synthetic", events, events, "--out", str(tmp_path / "pred"), *extra]


@pytest.mark.parametrize(
    "extra, message",
    [
        (
            ["--video", "{tmp}/missing/v.mp4"],
            "--video {tmp}/missing/v.mp4: the folder {tmp}/missing does not exist",
        ),
        (["--video", "{tmp}/v.avi"], "--video {tmp}/v.avi: the video must be an .mp4 file"),
        (["--video", "{tmp}/pred/v.mp4"], "put the video outside --out"),
        (["--pointcloud"], "--pointcloud needs --calibration"),
        (["--depth-range", "5", "1", "--calibration", "c.yaml"], "--depth-range must be NEAR FAR metres"),
        (["--video", "{tmp}/v.mp4", "--video-fps", "0"], "--video-fps must be a frame rate above 0"),
    ],
    ids=["folder-missing", "not-mp4", "inside-out", "pointcloud-without-calibration", "depth-range", "fps"],
)
def test_bad_view_options_are_refused_in_one_line_before_any_work(tmp_path, capsys, extra, message):
    (tmp_path / "pred").mkdir()
    extra = [e.format(tmp=tmp_path) for e in extra]
    assert main(predict_args(tmp_path, *extra)) == 2
    err = capsys.readouterr().err
    assert message.format(tmp=tmp_path) in err and len(err.strip().splitlines()) == 1
    assert os.listdir(tmp_path / "pred") == [] and not list(tmp_path.glob("*.mp4"))


def test_a_video_path_that_is_a_link_is_refused_and_its_target_untouched(tmp_path, capsys):
    target = tmp_path / "precious.mp4"
    target.write_bytes(b"keep me")
    (tmp_path / "v.mp4").symlink_to(target)
    assert main(predict_args(tmp_path, "--video", str(tmp_path / "v.mp4"), "--force")) == 2
    assert "is a symbolic link" in capsys.readouterr().err
    assert target.read_bytes() == b"keep me" and not (tmp_path / "pred").exists()


def test_an_existing_video_is_replaced_only_with_force(tmp_path, capsys):
    (tmp_path / "v.mp4").write_bytes(b"old")
    assert main(predict_args(tmp_path, "--video", str(tmp_path / "v.mp4"))) == 2
    assert "the file exists (--force replaces it)" in capsys.readouterr().err
    assert (tmp_path / "v.mp4").read_bytes() == b"old"


def test_a_codec_this_opencv_cannot_encode_is_refused_naming_it(tmp_path, capfd):
    try:
        check_codec("avc1", tmp_path)
    except VideoError:
        pass
    else:
        pytest.skip("this OpenCV encodes H.264: no missing codec to refuse")
    assert main(predict_args(tmp_path, "--video", str(tmp_path / "v.mp4"), "--video-codec", "avc1")) == 2
    err = capfd.readouterr().err  # FFmpeg's own lines (file descriptor 2) are not shown either
    assert "--video-codec avc1: this OpenCV" in err and "cannot encode H.264" in err
    assert len(err.strip().splitlines()) == 1
    assert os.listdir(tmp_path) == []
