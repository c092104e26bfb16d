"""StereoEventSource: one way from two event files to the network input, for predict and the data set."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import torch

from conftest import random_events
from evstereo.data import DsecStereo, RepresentationConfig, StereoEventSource
from evstereo.data.rectification import RectifyLookup
from evstereo.events import (
    DsecEventReader,
    EventSource,
    InMemoryEventSource,
    identity_rectify_map,
    load_rectify_map,
    mixed_density_stack,
    motion_confidence,
    read_events,
    rectify_events,
    write_rectify_map,
)
from evstereo.inference.predict import PredictOptions, predict_recording
from evstereo.inference.predictor import Predictor, PredictorOptions
from test_data_helpers import HEIGHT, SHIFTED_MAP_SEQUENCE, TRAIN, WIDTH, build_tree

SEQUENCE = TRAIN[2]  # rectified below with a map that moves, scales and drops events
COUNT = RepresentationConfig(num_channels=10, num_events=3_000, tau_us=20_000.0)
TIME = RepresentationConfig(num_channels=10, window="time", window_us=15_000, tau_us=20_000.0)


def warped_map(height: int, width: int, dx: float) -> np.ndarray:
    """A rectify map that is not a shift: scaled, sheared and moved (some pixels land outside)."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    return np.stack([0.97 * xs + 0.04 * ys + dx, 0.98 * ys - 0.02 * xs + 0.6], axis=-1)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = build_tree(tmp_path_factory.mktemp("dsec"))
    for camera, dx in (("left", 0.7), ("right", -0.4)):
        write_rectify_map(
            root / "train" / SEQUENCE / "events" / camera / "rectify_map.h5", warped_map(HEIGHT, WIDTH, dx)
        )
    return root


def event_files(tree, sequence=SEQUENCE):
    folder = tree / "train" / sequence / "events"
    return folder / "left" / "events.h5", folder / "right" / "events.h5"


def test_readers_and_in_memory_events_are_event_sources(tree):
    events = random_events(100, 4, 5)
    assert isinstance(InMemoryEventSource(events), EventSource)
    assert isinstance(DsecEventReader(event_files(tree)[0], HEIGHT, WIDTH), EventSource)
    sequence = DsecStereo(tree, "train", sequences=(SEQUENCE,)).sequences[0]
    assert all(isinstance(reader, EventSource) for reader in sequence.readers.values())
    assert sequence.source.rectification == "rectify_map.h5 of each camera"


@pytest.mark.parametrize("representation", [COUNT, TIME], ids=["count", "time"])
@pytest.mark.parametrize("sequence", [SEQUENCE, SHIFTED_MAP_SEQUENCE])
def test_network_input_is_the_data_sets_sample_of_the_frame(tree, sequence, representation):
    data = DsecStereo(
        tree,
        "train",
        sequences=(sequence,),
        representation=dataclasses.asdict(representation),
        pad_multiple=1,
    )
    source = StereoEventSource.from_files(*event_files(tree, sequence))
    assert source.rectification == "rectify_map.h5 beside each events.h5"
    assert (source.height, source.width) == (data.height, data.width)
    for index in (0, 3, len(data) - 1):
        sample = data[index]
        batch = source.network_input(sample["timestamp_us"], representation)
        assert set(batch) == {"left_mes", "right_mes", "left_motion", "right_motion"}
        for key, value in batch.items():
            assert value.dtype == torch.float32 and value.shape[0] == 1, key
            assert torch.equal(value[0], sample[key]), (key, index)


def reference_network_input(left_path, right_path, timestamp_us: int, rep: RepresentationConfig) -> dict:
    """What predict computed before the stereo source: whole files, the event core's own rectification."""
    maps = [load_rectify_map(path.parent / "rectify_map.h5") for path in (left_path, right_path)]
    height, width = maps[0].shape[:2]
    events = [read_events(path, height, width) for path in (left_path, right_path)]
    if rep.window == "count":
        windows = [e.newest(rep.num_events, before=timestamp_us) for e in events]
        start = max(int(w.t[0]) for w in windows)
        stop = min(int(w.t[-1]) for w in windows) + 1
    else:
        first = max(int(e.t[0]) for e in events)
        last = min(int(e.t[-1]) for e in events)
        start, stop = max(timestamp_us - rep.window_us, first), min(timestamp_us, last + 1)
        windows = events
    batch = {}
    for side, window, rectify_map in zip(("left", "right"), windows, maps):
        rectified = rectify_events(window.time_window(start, stop), rectify_map)
        mes = mixed_density_stack(rectified, height, width, rep.num_channels, None)
        motion = motion_confidence(rectified, height, width, rep.tau_us)
        batch[f"{side}_mes"] = torch.from_numpy(mes)[None]
        batch[f"{side}_motion"] = torch.from_numpy(motion)[None]
    return batch


@pytest.mark.parametrize(
    "changes", [{"num_events": 3_000}, {"window": "time", "window_us": 15_000}], ids=["count", "time"]
)
def test_predict_writes_what_the_previous_implementation_computed(
    tree, untrained_checkpoint, tmp_path, changes
):
    left_path, right_path = event_files(tree)
    options = PredictorOptions(untrained_checkpoint, representation=changes)
    predictor = Predictor(options)  # what predict runs
    model, rep = predictor.model, predictor.representation
    timestamps = [1_000_250_000, 1_000_431_000, 1_000_699_999]
    out = tmp_path / "pred"
    summary = predict_recording(PredictOptions(options, left_path, right_path, out, timestamps=timestamps))
    assert summary.frames == len(timestamps)
    for index, timestamp in enumerate(timestamps):
        with torch.no_grad():
            expected = model(reference_network_input(left_path, right_path, timestamp, rep))["disparity"]
        expected = np.maximum(expected[0, 0].numpy().astype(np.float64), 0.0)
        written = cv2.imread(str(out / "disparity" / f"{index:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(written, np.rint(expected * 256).astype(np.uint16)), index


def test_an_in_memory_source_gives_what_the_file_gives(tree):
    """A stream's buffers (events in memory) and the lookups of the files: the same network input."""
    left_path, right_path = event_files(tree)
    lookups = [RectifyLookup(load_rectify_map(p.parent / "rectify_map.h5")) for p in (left_path, right_path)]
    buffers = [InMemoryEventSource(read_events(p, HEIGHT, WIDTH), str(p)) for p in (left_path, right_path)]
    in_memory = StereoEventSource(*buffers, *lookups)
    from_files = StereoEventSource.from_files(left_path, right_path)
    assert in_memory.common_range == from_files.common_range
    for key, value in in_memory.network_input(1_000_431_000, COUNT).items():
        assert torch.equal(value, from_files.network_input(1_000_431_000, COUNT)[key]), key


def test_bad_pairs_are_refused_naming_what_is_wrong(tmp_path):
    small, large = random_events(50, 40, 64), random_events(50, 48, 64)
    with pytest.raises(ValueError, match="left sensor is 40x64, right is 48x64"):
        StereoEventSource(InMemoryEventSource(small), InMemoryEventSource(large))
    lookup = RectifyLookup(identity_rectify_map(48, 64))
    with pytest.raises(ValueError, match="small.npz: sensor is 40x64, its rectify map 48x64"):
        StereoEventSource(InMemoryEventSource(small, "small.npz"), InMemoryEventSource(small), lookup, lookup)
    empty = InMemoryEventSource(random_events(0, 40, 64), "empty.npz")
    with pytest.raises(ValueError, match="empty.npz: holds no events"):
        StereoEventSource(InMemoryEventSource(small), empty)
    later = InMemoryEventSource(small.shifted(10**6), "later.npz")
    with pytest.raises(ValueError, match="do not overlap the left events .* of early.npz"):
        StereoEventSource(InMemoryEventSource(small, "early.npz"), later)
    with pytest.raises(ValueError, match="different kinds"):
        StereoEventSource.from_files(tmp_path / "a.h5", tmp_path / "b.npz")


def test_a_calibration_of_another_size_is_refused_naming_both_sizes(tiny_tree, shared_data):
    """The real 480x640 DSEC calibration for a 48x64 recording with its own maps gave depth ten
    times too far and rc 0 (issue 33); the recording's own calibration is the positive control."""
    from evstereo.calibration import CalibrationError, StereoCalibration

    sequence = tiny_tree / "test" / "synth_planes_test_00"
    left, right = (sequence / "events" / camera / "events.h5" for camera in ("left", "right"))
    own = StereoCalibration.from_dsec_yaml(sequence / "calibration" / "cam_to_cam.yaml")
    assert StereoEventSource.from_files(left, right, calibration=own).height == own.left.rect_height
    dsec = StereoCalibration.from_dsec_yaml(shared_data / "dsec_calibration" / "cam_to_cam.yaml")
    with pytest.raises(CalibrationError) as raised:
        StereoEventSource.from_files(left, right, calibration=dsec)
    assert str(raised.value).startswith(
        f"{dsec.source}: the left camera is calibrated as a 480x640 sensor rectified to 480x640, but the "
        f"recording's is {own.left.height}x{own.left.width} rectified to {own.left.rect_height}x{own.left.rect_width}"
    )
