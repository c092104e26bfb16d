"""Cameras and rectify maps given the other way round: warned in one line when the events say so,
refused when the calibration says so; the right order is left in peace."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from conftest import REPO_ROOT
from evstereo.calibration import CalibrationError, StereoCalibration
from evstereo.data.config import RepresentationConfig
from evstereo.data.source import MapCalibrationWarning, StereoEventSource
from evstereo.events import (
    DsecEventReader,
    Events,
    identity_rectify_map,
    read_events,
    write_dsec_events,
    write_rectify_map,
)
from evstereo.inference import camera_order
from evstereo.inference.camera_order import (
    CameraOrderWarning,
    camera_order_evidence,
    warn_if_cameras_look_swapped,
)
from evstereo.inference.stream import StereoStream

REPRESENTATION = RepresentationConfig()
#: Rows the left camera of :func:`shifted_rig` sits off its rectified image.
SHIFT_ROWS = 6


def sequences(tiny_tree: Path) -> list[Path]:
    return sorted((tiny_tree / "test").iterdir())


def middle_frame(source: StereoEventSource) -> int:
    first, last = source.common_range
    return (first + last) // 2


def pair(sequence: Path, order=("left", "right"), **options) -> StereoEventSource:
    files = [sequence / "events" / camera / "events.h5" for camera in order]
    return StereoEventSource.from_files(*files, **options)


def test_the_order_given_wins_on_every_sequence_and_loses_when_swapped(tiny_tree):
    for sequence in sequences(tiny_tree):
        right_order = pair(sequence)
        evidence = camera_order_evidence(right_order, middle_frame(right_order), REPRESENTATION)
        assert evidence.as_given > 3 * evidence.cameras_swapped and not evidence.cameras_look_swapped
        swapped = pair(sequence, ("right", "left"))
        evidence = camera_order_evidence(swapped, middle_frame(swapped), REPRESENTATION)
        assert evidence.cameras_look_swapped, (sequence.name, evidence)
        assert evidence.maps_swapped is None  # one (identity) map for both cameras: nothing to exchange


def test_two_identical_views_look_like_no_order(tiny_tree, tmp_path):
    """Copies of one camera have no disparity either way: no doubt is raised."""
    left = sequences(tiny_tree)[0] / "events" / "left" / "events.h5"
    copy = tmp_path / "events.h5"
    shutil.copy(left, copy)
    shutil.copy(left.with_name("rectify_map.h5"), tmp_path)
    source = StereoEventSource.from_files(left, copy)
    evidence = camera_order_evidence(source, middle_frame(source), REPRESENTATION)
    assert not evidence.cameras_look_swapped and max(evidence.as_given, evidence.cameras_swapped) < 10
    with warnings.catch_warnings():
        warnings.simplefilter("error", CameraOrderWarning)
        warn_if_cameras_look_swapped(source, [middle_frame(source)], REPRESENTATION)


def test_predict_on_swapped_cameras_warns_in_one_line(tiny_tree, untrained_checkpoint, tmp_path):
    sequence = sequences(tiny_tree)[0]
    right, left = (str(sequence / "events" / camera / "events.h5") for camera in ("right", "left"))
    argv = ["predict", str(untrained_checkpoint), right, left, "--out", str(tmp_path / "p"), "--quiet"]
    done = subprocess.run(
        [sys.executable, "-m", "evstereo", *argv, "--max-frames", "1"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT / "src")},
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"evstereo predict: warning: {right} and {left} look swapped: "
    )
    assert lines[0].endswith("swap them (the left camera's events go first)")
    assert (tmp_path / "p" / "disparity" / "000000.png").is_file()


def shifted_rig(sequence: Path, folder: Path) -> tuple[Path, Path, Path]:
    """The sequence's left camera moved :data:`SHIFT_ROWS` rows up, as a raw camera, and the map
    that rectifies it: (raw left events, its map, the right camera's identity map)."""
    with DsecEventReader(sequence / "events" / "left" / "events.h5", 48, 64) as reader:
        events = reader.read_indices(0, len(reader))
    kept = events.y >= SHIFT_ROWS
    raw = Events.from_arrays(
        events.x[kept], events.y[kept] - SHIFT_ROWS, events.t[kept], events.p[kept], 48, 64
    )
    left_map = identity_rectify_map(48, 64)
    left_map[..., 1] += SHIFT_ROWS
    return (
        write_dsec_events(folder / "raw_left.h5", raw),
        write_rectify_map(folder / "left_map.h5", left_map),
        write_rectify_map(folder / "right_map.h5", identity_rectify_map(48, 64)),
    )


def test_swapped_rectify_maps_are_told_apart_from_the_right_ones(tiny_tree, tmp_path):
    sequence = sequences(tiny_tree)[0]
    raw_left, left_map, right_map = shifted_rig(sequence, tmp_path)
    right = sequence / "events" / "right" / "events.h5"
    given = StereoEventSource.from_files(raw_left, right, rectify_maps=(left_map, right_map))
    evidence = camera_order_evidence(given, middle_frame(given), REPRESENTATION)
    assert evidence.as_given > 3 * evidence.maps_swapped and not evidence.maps_look_swapped
    swapped = StereoEventSource.from_files(raw_left, right, rectify_maps=(right_map, left_map))
    with pytest.warns(CameraOrderWarning) as caught:
        evidence = warn_if_cameras_look_swapped(swapped, [middle_frame(swapped)], REPRESENTATION)
    assert evidence.maps_look_swapped and not evidence.cameras_look_swapped
    message = str(caught[0].message)
    assert message.startswith(
        f"the rectify maps of {raw_left} and {right} look swapped (given rectify maps {right_map}, {left_map})"
    )


def test_a_stream_fed_swapped_cameras_warns_once(tiny_tree, untrained_checkpoint):
    sequence = sequences(tiny_tree)[0]
    left, right = (read_events(sequence / "events" / c / "events.h5", 48, 64) for c in ("left", "right"))
    stream = StereoStream.from_checkpoint(untrained_checkpoint, rate_hz=20.0, sensor_size=(48, 64))
    first, last = int(left.t[0]), int(left.t[-1])
    frames = []
    with pytest.warns(CameraOrderWarning) as caught:
        for start in range(first, last, 20_000):
            frames += stream.push_left(right.time_window(start, start + 20_000))
            frames += stream.push_right(left.time_window(start, start + 20_000))
    assert len(frames) >= 2
    assert [str(w.message).split(":")[0] for w in caught] == ["left camera and right camera look swapped"]


@pytest.fixture
def real_rig(shared_data, tmp_path):
    """The real DSEC calibration, its two maps, and the real Gen3 recording as both cameras
    (a copy as the right one): (left events, right events, left map, right map, calibration)."""
    folder = shared_data / "dsec_calibration"
    right = tmp_path / "right.h5"
    shutil.copy(shared_data / "real_gen3_vga" / "events.h5", right)
    calibration = StereoCalibration.from_dsec_yaml(folder / "cam_to_cam.yaml")
    left = shared_data / "real_gen3_vga" / "events.h5"
    return left, right, folder / "rectify_map_left.h5", folder / "rectify_map_right.h5", calibration


def test_the_real_calibrations_maps_swapped_are_refused(real_rig):
    left, right, left_map, right_map, calibration = real_rig
    with warnings.catch_warnings():
        warnings.simplefilter("error", MapCalibrationWarning)
        StereoEventSource.from_files(left, right, rectify_maps=(left_map, right_map), calibration=calibration)
    with pytest.raises(CalibrationError) as refused:
        StereoEventSource.from_files(left, right, rectify_maps=(right_map, left_map), calibration=calibration)
    assert str(refused.value).startswith(
        f"{right_map} and {left_map} are swapped: by {calibration.source} the first is the right camera's "
        "rectify map (median 0.00 px from it, 9.24 px from the left's)"
    )


def test_maps_of_another_calibration_are_warned_about(real_rig):
    left, right, left_map, _, calibration = real_rig
    with pytest.warns(MapCalibrationWarning) as caught:
        StereoEventSource.from_files(left, right, rectify_maps=(left_map, left_map), calibration=calibration)
    assert "the rectify maps lie a median 0.00 px (left) and 9.24 px (right) from those of" in str(
        caught[0].message
    )


def test_a_large_frame_is_looked_at_in_its_centre(tiny_tree, monkeypatch):
    """The matcher's memory grows with the pixels: beyond MAX_LOOK_SIZE a frame is read on its
    halved centre (here a bound of 10x20 on the 24x32 halved tiny frame)."""
    monkeypatch.setattr(camera_order, "MAX_LOOK_SIZE", (10, 20))
    source = pair(sequences(tiny_tree)[0])
    evidence = camera_order_evidence(source, middle_frame(source), REPRESENTATION)
    assert evidence.pixels == 10 * 20
