import numpy as np
import pytest

from evstereo.calibration import StereoCalibration
from evstereo.events import (
    Events,
    identity_rectify_map,
    load_rectify_map,
    rectify_events,
    rectify_map_from_calibration,
    write_rectify_map,
)


@pytest.mark.parametrize("side, camera", [("left", "left"), ("right", "right")])
def test_maps_built_from_cam_to_cam_agree_with_the_shared_maps(shared_data, side, camera):
    calibration = StereoCalibration.from_dsec_yaml(shared_data / "dsec_calibration" / "cam_to_cam.yaml")
    built = rectify_map_from_calibration(getattr(calibration, camera))
    reference = load_rectify_map(shared_data / "dsec_calibration" / f"rectify_map_{side}.h5")
    assert built.shape == reference.shape == (480, 640, 2)
    inside = (
        (reference[..., 0] >= 0)
        & (reference[..., 0] < 640)
        & (reference[..., 1] >= 0)
        & (reference[..., 1] < 480)
    )
    assert inside.mean() > 0.85
    error = np.linalg.norm(built - reference, axis=-1)[inside]
    assert error.max() < 0.01, error.max()


def test_rectification_moves_events_and_counts_the_dropped(tmp_path):
    height, width = 4, 6
    rectify_map = identity_rectify_map(height, width)
    rectify_map[..., 0] += 1.4  # everything moves 1.4 px right: rounds to +1
    rectify_map[0, 0] = (-3.0, 0.0)  # pixel (0, 0) lands outside
    path = write_rectify_map(tmp_path / "rectify_map.h5", rectify_map)
    loaded = load_rectify_map(path)
    events = Events.from_arrays([0, 2, 5, 3], [0, 1, 3, 2], [1, 2, 3, 4], [1, 0, 1, 0], height, width)
    rectified = rectify_events(events, loaded)
    assert rectified.dropped_outside == 2  # (0,0) mapped to x=-3, (5,3) mapped to x=6.4
    assert rectified.x.tolist() == [3, 4] and rectified.y.tolist() == [1, 2]
    assert rectified.t.tolist() == [2, 4] and rectified.p.tolist() == [0, 0]


def test_identity_map_is_a_no_op():
    events = Events.from_arrays([0, 5, 3], [0, 3, 1], [1, 2, 3], [1, 0, 1], 4, 6)
    rectified = rectify_events(events, identity_rectify_map(4, 6))
    assert rectified.equals(events) and rectified.dropped_outside == 0


def test_map_and_sensor_size_must_agree():
    events = Events.from_arrays([0], [0], [1], [1], 4, 6)
    with pytest.raises(ValueError, match="rectify map is 4x5"):
        rectify_events(events, identity_rectify_map(4, 5))
