"""StereoStream: live packets of two cameras give the frames ``predict`` computes from the files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import random_events
from evstereo.disparity_io import read_disparity_png
from evstereo.events import Events, EventsError, read_events
from evstereo.experiment.loading import load_trained_model
from evstereo.inference.predict import PredictOptions, predict_recording
from evstereo.inference.predictor import PredictorOptions
from evstereo.stream import BufferBound, StereoStream

HEIGHT, WIDTH = 48, 64
SEQUENCE = "synth_planes_test_00"
RATE_HZ = 40.0
RIGHT_LAG_US = 25_000
WINDOWS = {"count": {}, "time": {"window": "time", "window_us": 60_000}}
EVENT_FIELDS = [("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.uint8)]


def sequence_files(tiny_tree):
    folder = tiny_tree / "test" / SEQUENCE
    events = [folder / "events" / camera / "events.h5" for camera in ("left", "right")]
    return (
        events,
        [path.parent / "rectify_map.h5" for path in events],
        folder / "calibration" / "cam_to_cam.yaml",
    )


def random_packets(events: Events, rng: np.random.Generator, count: int) -> list[Events]:
    """``events`` cut at random places into ``count`` packets of random sizes (some empty)."""
    cuts = np.sort(rng.integers(0, len(events) + 1, count - 1))
    bounds = [0, *cuts.tolist(), len(events)]
    return [events[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def in_packet_form(packet: Events, form: int):
    """The packet as ``Events`` (0), a dict of arrays (1) or a structured array (2)."""
    if form == 0:
        return packet
    if form == 1:
        return {"x": packet.x, "y": packet.y, "t": packet.t, "p": packet.p}
    array = np.empty(len(packet), EVENT_FIELDS)
    for name, _ in EVENT_FIELDS:
        array[name] = getattr(packet, name)
    return array


def live_feed(left: list[Events], right: list[Events], right_lag_us: int) -> list[tuple[str, Events]]:
    """Both cameras' packets in the order they arrive: a packet as its newest event is recorded,
    the right camera ``right_lag_us`` later (an empty packet arrives with the one before it)."""
    arrivals = []
    for camera, packets, lag in (("left", left, 0), ("right", right, right_lag_us)):
        arrival = 0
        for number, packet in enumerate(packets):
            arrival = int(packet.t[-1]) + lag if len(packet) else arrival
            arrivals.append((arrival, camera, number, packet))
    return [(camera, packet) for _, camera, _, packet in sorted(arrivals, key=lambda a: a[:3])]


@pytest.mark.parametrize("window", WINDOWS)
def test_a_live_feed_gives_the_frames_predict_gives(untrained_checkpoint, tiny_tree, tmp_path, window):
    event_paths, map_paths, calibration = sequence_files(tiny_tree)
    out = tmp_path / "pred"
    options = PredictorOptions(untrained_checkpoint, representation=WINDOWS[window], calibration=calibration)
    predict_recording(PredictOptions(options, *event_paths, out, rate_hz=RATE_HZ))
    rows = (out / "timestamps.csv").read_text().splitlines()[1:]
    expected_times = [int(row.split(",")[1]) for row in rows]
    stream = StereoStream.from_checkpoint(
        untrained_checkpoint, rate_hz=RATE_HZ, rectify_maps=map_paths, calibration=calibration,
        representation=WINDOWS[window],
    )  # fmt: skip
    rng = np.random.default_rng(1)
    left, right = (random_packets(read_events(path, HEIGHT, WIDTH), rng, 40) for path in event_paths)
    newest = {"left": None, "right": None}
    frames = []
    for number, (camera, packet) in enumerate(live_feed(left, right, RIGHT_LAG_US)):
        frames += stream.push(camera, in_packet_form(packet, number % 3))
        if len(packet):
            newest[camera] = int(packet.t[-1])
        made = [frame.timestamp_us for frame in frames]
        if None in newest.values():
            assert made == []
            continue
        both_recorded = min(newest.values())
        # Due once both cameras recorded its grid time, within 0.5 us of its timestamp: a frame at or
        # before the time both recorded may be made by now, one a whole us before it must be.
        assert made == [t for t in expected_times if t <= both_recorded][: len(made)]
        assert made[-1:] >= [t for t in expected_times if t <= both_recorded - 1][-1:]
    assert [frame.timestamp_us for frame in frames] == expected_times
    assert [frame.index for frame in frames] == list(range(len(expected_times)))
    for frame in frames:
        name = f"{frame.index:06d}"
        assert frame.disparity.dtype == np.float32 and frame.disparity.shape == (HEIGHT, WIDTH)
        assert frame.disparity.std() > 0.1
        written = read_disparity_png(out / "disparity" / f"{name}.png")
        np.testing.assert_allclose(frame.disparity, written, rtol=0, atol=0.5 / 256 + 1e-6)
        np.testing.assert_allclose(frame.depth, np.load(out / "depth" / f"{name}.npy"), rtol=1e-6)


@pytest.mark.parametrize("window", WINDOWS)
def test_the_buffers_stay_bounded_over_a_long_feed(untrained_checkpoint, window):
    model, config, _ = load_trained_model(untrained_checkpoint)
    rep = dataclasses.replace(config.data.representation, **WINDOWS[window])
    rate_hz, seconds, events_per_s, packet_us = 10.0, 4, 20_000, 5_000
    stream = StereoStream(model, rep, rate_hz=rate_hz, sensor_size=(HEIGHT, WIDTH))
    n = seconds * events_per_s
    feeds = [random_events(n, HEIGHT, WIDTH, seed, seconds * 10**6) for seed in (1, 2)]
    packets = [
        [events.time_window(t, t + packet_us) for t in range(0, seconds * 10**6, packet_us)]
        for events in feeds
    ]
    largest = 0
    frames = 0
    for camera, packet in live_feed(*packets, right_lag_us=30_000):
        frames += len(stream.push(camera, packet))
        largest = max(largest, *stream.buffered_events.values())
    # What a coming frame needs, plus up to two frame intervals, the lag and a packet not yet used.
    needed = rep.num_events if rep.window == "count" else rep.window_us * events_per_s / 1e6
    ahead_s = 2 / rate_hz + 0.030 + packet_us / 1e6
    assert frames >= seconds * rate_hz - 2
    assert largest <= 1.1 * (needed + ahead_s * events_per_s) < n / 5


def plain_stream(checkpoint) -> StereoStream:
    """A stream of the events as they are (not rectified), without depth."""
    return StereoStream.from_checkpoint(checkpoint, rate_hz=RATE_HZ, sensor_size=(HEIGHT, WIDTH))


@pytest.fixture(scope="module")
def feed(tiny_tree, untrained_checkpoint):
    """A live feed of the tiny sequence and the frames a :func:`plain_stream` makes of it."""
    event_paths, _, _ = sequence_files(tiny_tree)
    rng = np.random.default_rng(2)
    left, right = (random_packets(read_events(path, HEIGHT, WIDTH), rng, 12) for path in event_paths)
    packets = live_feed(left, right, RIGHT_LAG_US)
    stream = plain_stream(untrained_checkpoint)
    return packets, [frame for packet in packets for frame in stream.push(*packet)]


def bad_packets(last_t: int) -> dict:
    """Packets each wrong in one way, for a camera whose newest event is at ``last_t``, with what
    the error says (the camera and the packet's number are checked apart)."""
    t = np.arange(last_t, last_t + 4, dtype=np.int64)
    good = {"x": np.array([1, 2, 3, 4]), "y": np.array([0, 1, 2, 3]), "t": t, "p": np.array([0, 1, 1, 0])}
    return {
        "time backwards in the packet": ({**good, "t": t[[0, 1, 3, 2]]}, r"not sorted: t\[3\]="),
        "time backwards after a packet": ({**good, "t": t - 1}, rf"time went backwards: t\[0\]={last_t - 1} us"),
        "float times": ({**good, "t": t.astype(np.float64)}, r"field 't' must hold integers, got dtype float64"),
        "outside the sensor": ({**good, "x": np.array([1, 2, WIDTH, 4])}, r"outside the 48x64 sensor; first at index 2"),
        "polarity 2": ({**good, "p": np.array([0, 2, 1, 0])}, r"polarity must be 0/1 .*p\[1\]=2"),
        "polarity mixed with -1": ({**good, "p": np.array([0, 1, -1, 0])}, r"p\[2\]=-1"),
        "no polarity": ({k: v for k, v in good.items() if k != "p"}, r"no field 'p'"),
        "not a packet": ([(1, 0, last_t, 1)], r"a packet must be Events, a structured array or a mapping"),
        "another sensor": (random_events(3, HEIGHT, WIDTH + 1).shifted(last_t), r"events of a 48x65 sensor"),
    }  # fmt: skip


@pytest.mark.parametrize("case", list(bad_packets(0)))
@pytest.mark.parametrize("camera", ["left", "right"])
def test_a_refused_packet_names_camera_and_index_and_changes_nothing(
    untrained_checkpoint, feed, camera, case
):
    feed, expected = feed
    stream = plain_stream(untrained_checkpoint)
    half = len(feed) // 2
    made = [frame for packet in feed[:half] for frame in stream.push(*packet)]
    assert 0 < len(made) < len(expected)
    accepted = sum(1 for c, _ in feed[:half] if c == camera)
    newest = max(int(packet.t[-1]) for c, packet in feed[:half] if c == camera and len(packet))
    before = stream.buffered_events
    packet, message = bad_packets(newest)[case]
    with pytest.raises(EventsError, match=rf"^{camera} camera, packet {accepted}: .*{message}"):
        stream.push(camera, packet)
    assert stream.buffered_events == before
    made += [frame for packet in feed[half:] for frame in stream.push(*packet)]
    assert [f.timestamp_us for f in made] == [f.timestamp_us for f in expected]
    assert [f.index for f in made] == [f.index for f in expected]
    for frame, reference_frame in zip(made, expected):
        assert np.array_equal(frame.disparity, reference_frame.disparity) and frame.depth is None


def test_a_stream_refuses_what_it_cannot_run(untrained_checkpoint):
    model, config, _ = load_trained_model(untrained_checkpoint)
    rep = config.data.representation
    with pytest.raises(
        ValueError, match="rate must be a positive, finite number of frames per second, got 0"
    ):
        StereoStream(model, rep, rate_hz=0, sensor_size=(HEIGHT, WIDTH))
    with pytest.raises(ValueError, match="needs the sensor size"):
        StereoStream(model, rep, rate_hz=RATE_HZ)
    maps = (np.zeros((HEIGHT, WIDTH, 2), np.float32),) * 2
    with pytest.raises(ValueError, match="left camera: sensor is 40x64, its rectify map 48x64"):
        StereoStream(model, rep, rate_hz=RATE_HZ, sensor_size=(40, WIDTH), rectify_maps=maps)
    stream = StereoStream(model, rep, rate_hz=RATE_HZ, sensor_size=(HEIGHT, WIDTH))
    with pytest.raises(ValueError, match="camera must be 'left' or 'right', got 'middle'"):
        stream.push("middle", random_events(3, HEIGHT, WIDTH))


def test_a_stalled_camera_meets_the_streams_buffer_bound(untrained_checkpoint):
    """The left camera delivers, the right stalls: no frame can be made, and the left buffer stops
    at the stream's bound (refused, the stream unchanged), or keeps only the newest (dropped)."""
    model, config, _ = load_trained_model(untrained_checkpoint)
    rep = config.data.representation
    packets = [
        random_events(500, HEIGHT, WIDTH, seed, 50_000).shifted(k * 50_000) for k, seed in enumerate(range(4))
    ]
    refusing = StereoStream(
        model, rep, sensor_size=(HEIGHT, WIDTH), buffer_bound=BufferBound(max_events=1_200)
    )
    for packet in packets[:2]:
        assert refusing.push("left", packet) == []
    with pytest.raises(EventsError, match="over its bound of 1,200"):
        refusing.push("left", packets[2])
    assert refusing.buffered_events["left"] == 1_000
    dropping = StereoStream(
        model, rep, sensor_size=(HEIGHT, WIDTH), buffer_bound=BufferBound(1_200, on_overflow="drop")
    )
    with pytest.warns(UserWarning, match="dropping the oldest"):
        for packet in packets:
            dropping.push("left", packet)
    assert dropping.buffered_events["left"] == 1_200
    with pytest.raises(ValueError, match="on_overflow must be one of"):
        StereoStream(model, rep, sensor_size=(HEIGHT, WIDTH), buffer_bound=BufferBound(10, "wait"))


def test_camera_clocks_hours_apart_are_refused(untrained_checkpoint):
    """Clocks 2^62 µs apart (each camera counting from its own origin): the packet is refused at
    once, naming both clocks, instead of both buffers growing until the bound."""
    model, config, _ = load_trained_model(untrained_checkpoint)
    stream = StereoStream(model, config.data.representation, sensor_size=(HEIGHT, WIDTH))
    assert stream.push("left", random_events(500, HEIGHT, WIDTH, 0, 50_000)) == []
    far = random_events(500, HEIGHT, WIDTH, 1, 50_000).shifted(2**62)
    with pytest.raises(
        EventsError, match=r"^right camera, packet 0: refused: .* h from the left camera's newest"
    ):
        stream.push("right", far)
    assert stream.buffered_events == {"left": 500, "right": 0}
    late = random_events(500, HEIGHT, WIDTH, 2, 50_000).shifted(1_800_000_000)  # half an hour late: a stall
    assert stream.push("right", late) == [] and stream.buffered_events["right"] == 500
