"""The event simulator: threshold crossings, polarity, refractory period, the photoreceptor low-pass,
leak and shot noise, timestamp jitter, time order, bounds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from evstereo.events import concatenate
from evstereo.synthetic import (
    EventConfig,
    EventSimulator,
    MotionConfig,
    PlanarSurface,
    RigTrajectory,
    Scene,
    SmoothPath,
    StereoRig,
    sensor_preset,
    simulate_sequence,
)
from evstereo.synthetic.event_simulator import photoreceptor_intensity

NOISELESS = sensor_preset("clean")
RIG = StereoRig(height=32, width=48, focal_px=40.0, baseline_m=0.5)
GT_TIMES = 10**9 + np.arange(6) * 100_000


def counts_per_pixel(events, height, width, polarity):
    keep = events.p == polarity
    return np.bincount(events.y[keep].astype(np.int64) * width + events.x[keep], minlength=height * width)


@pytest.mark.parametrize("steps", [1, 7])
@pytest.mark.parametrize("k", [1, 3, 6])
def test_a_log_step_of_k_thresholds_gives_k_or_k_minus_1_events_of_its_sign(k, steps):
    threshold = 0.2
    simulator = EventSimulator(
        dataclasses.replace(NOISELESS, threshold_on=threshold, threshold_off=threshold),
        20,
        30,
        np.random.default_rng(0),
    )
    base = np.full((20, 30), -1.0)
    change = np.zeros((20, 30))
    change[:, :15] = k * threshold + 1e-9  # left half brightens, right half darkens
    change[:, 15:] = -k * threshold - 1e-9
    simulator.start(base, 0)
    parts = [simulator.advance(base + change * (i + 1) / steps, 1000 * (i + 1)) for i in range(steps)]
    t = np.concatenate([e.t for e in parts])
    on = sum(counts_per_pixel(e, 20, 30, 1) for e in parts).reshape(20, 30)
    off = sum(counts_per_pixel(e, 20, 30, 0) for e in parts).reshape(20, 30)
    # The reference starts uniformly inside the threshold band, so a pixel fires k or k - 1 times.
    assert set(np.unique(on[:, :15])) <= {k - 1, k} and np.all(off[:, :15] == 0)
    assert set(np.unique(off[:, 15:])) <= {k - 1, k} and np.all(on[:, 15:] == 0)
    assert k - 1 <= on[:, :15].mean() <= k and k - 0.8 < on[:, :15].mean()
    assert np.all(np.diff(t) >= 0) and t.min() >= 1 and t.max() <= 1000 * steps


def test_crossing_times_are_interpolated_linearly():
    simulator = EventSimulator(
        dataclasses.replace(NOISELESS, threshold_on=0.25), 1, 4, np.random.default_rng(1)
    )
    simulator.start(np.zeros((1, 4)), 1_000)
    reference = simulator._reference.copy()
    events = simulator.advance(np.full((1, 4), 1.0), 11_000)  # +1 log unit over 10 ms
    for x, t in zip(events.x, events.t):
        first = reference[x] + 0.25
        crossings = 1_000 + 10_000 * (first + 0.25 * np.arange(5))
        assert np.min(np.abs(crossings - t)) < 1.0


def test_refractory_period_separates_events_and_drops_the_change_during_it():
    config = dataclasses.replace(NOISELESS, refractory_us=2_000.0)
    simulator = EventSimulator(config, 1, 1, np.random.default_rng(2))
    simulator.start(np.zeros((1, 1)), 0)
    # +0.2 per ms for 10 ms: without refractory 10 events, with 2 ms refractory at most one per 2 ms.
    parts = [simulator.advance(np.full((1, 1), 0.2 * (i + 1)), 1000 * (i + 1)) for i in range(10)]
    t = np.concatenate([e.t for e in parts])
    assert 3 <= len(t) <= 5
    assert np.all(np.diff(t) >= 2_000)


def test_a_static_scene_without_noise_gives_no_event():
    data = static_scene(NOISELESS)
    assert all(len(e) == 0 for e in data.events.values())


def test_a_static_scene_gives_shot_noise_at_the_configured_rate():
    rate, duration = 2.0, 2.0
    config = dataclasses.replace(NOISELESS, shot_noise_rate_hz=rate, shot_noise_bright_factor=1.0)
    data = static_scene(config, duration)
    expected = rate * RIG.height * RIG.width * duration
    for events in data.events.values():
        assert abs(len(events) - expected) < 5 * np.sqrt(expected)
        assert 0.45 < events.p.mean() < 0.55
        per_pixel = np.bincount(
            events.y.astype(np.int64) * RIG.width + events.x, minlength=RIG.height * RIG.width
        )
        assert per_pixel.max() < 20  # background activity is spread out, no pixel dominates


def test_hot_pixels_fire_at_their_rate():
    hot_rate, duration = 200.0, 2.0
    config = dataclasses.replace(
        NOISELESS, hot_pixel_fraction=3 / (RIG.height * RIG.width), hot_pixel_rate_hz=hot_rate
    )
    data = static_scene(config, duration)
    for events in data.events.values():
        per_pixel = np.bincount(
            events.y.astype(np.int64) * RIG.width + events.x, minlength=RIG.height * RIG.width
        )
        hot = np.flatnonzero(per_pixel)
        assert len(hot) == 3
        assert np.all(np.abs(per_pixel[hot] - hot_rate * duration) < 5 * np.sqrt(hot_rate * duration))
    left, right = (
        set(np.flatnonzero(counts_per_pixel(data.events[c], RIG.height, RIG.width, 1))) for c in data.events
    )
    assert left != right  # each camera has its own defects


def random_plane(depth_m: float = 4.0) -> PlanarSurface:
    """A fronto-parallel plane with white-noise texture (every texel an edge), 400 x 400 texels about
    as large as a pixel where it stands (the mip-mapping then keeps their contrast)."""
    texture = np.exp(np.random.default_rng(4).uniform(-2, 0, (400, 400))).astype(np.float32)
    axis_u, axis_v = np.array([1.0, 0, 0]), np.array([0, -1.0, 0])
    return PlanarSurface(
        SmoothPath.fixed([0, 0, depth_m]),
        axis_u,
        axis_v,
        None,
        texture,
        depth_m / RIG.focal_px,
        np.array([199.5, 199.5]),
    )


def moving_rig(velocity, angular_velocity) -> RigTrajectory:
    zero = np.zeros(3)
    return RigTrajectory(
        SmoothPath(zero, np.asarray(velocity, float), zero, zero, zero),
        SmoothPath(zero, np.asarray(angular_velocity, float), zero, zero, zero),
    )


def moving_scene(
    config: EventConfig, motion: MotionConfig | None = None, rig_motion: RigTrajectory | None = None
):
    rig_motion = moving_rig([0.5, 0.3, 0.2], [0.1, -0.2, 0.1]) if rig_motion is None else rig_motion
    rngs = {c: np.random.default_rng(i) for i, c in enumerate(("left", "right"))}
    scene = Scene((random_plane(),), rig_motion, 0.5)
    return simulate_sequence(scene, RIG, GT_TIMES, config, motion or MotionConfig(), 0.6, rngs)


def static_scene(config: EventConfig, duration_s: float = 2.0):
    gt = 10**9 + np.arange(int(round(duration_s * 10)) + 1) * 100_000
    rngs = {c: np.random.default_rng(i) for i, c in enumerate(("left", "right"))}
    scene = Scene((random_plane(),), RigTrajectory.static(), duration_s)
    return simulate_sequence(scene, RIG, gt, config, MotionConfig(), 0.6, rngs)


def test_events_are_sorted_inside_the_sensor_and_after_the_first_map():
    data = moving_scene(EventConfig(shot_noise_rate_hz=5.0, hot_pixel_fraction=0.01))
    for events in data.events.values():
        assert len(events) > 5000
        assert np.all(np.diff(events.t) >= 0)
        assert events.x.max() < RIG.width and events.y.max() < RIG.height
        assert events.t[0] > GT_TIMES[0] and events.t[-1] <= GT_TIMES[-1]
        assert (
            events.x.dtype == np.uint16 and events.t.dtype == np.int64 and set(np.unique(events.p)) == {0, 1}
        )


def smallest_gap_per_pixel(events) -> np.ndarray:
    pixel = events.y.astype(np.int64) * RIG.width + events.x
    order = np.lexsort((events.t, pixel))
    return np.diff(events.t[order])[np.diff(pixel[order]) == 0]


def test_refractory_period_holds_for_every_pixel_of_a_rendered_scene():
    refractory = 6_000.0
    fast = moving_rig([1.0, 0.5, 0.0], [0.3, 0.6, 0.0])
    free = smallest_gap_per_pixel(moving_scene(NOISELESS, rig_motion=fast).events["left"])
    assert free.min() < refractory  # without the refractory period some pixels fire faster
    limited = moving_scene(dataclasses.replace(NOISELESS, refractory_us=refractory), rig_motion=fast)
    gaps = smallest_gap_per_pixel(limited.events["left"])
    assert len(gaps) > 100 and gaps.min() >= refractory


def test_subframes_are_dense_enough_that_no_point_moves_more_than_the_bound():
    assert moving_scene(NOISELESS).largest_subframe_shift_px <= MotionConfig().max_subframe_shift_px
    yawing = moving_rig([0, 0, 0], [0, 1.0, 0])
    fine = moving_scene(NOISELESS, MotionConfig(max_subframe_shift_px=0.5), yawing)
    assert fine.largest_subframe_shift_px <= 0.5
    # Yawing at 1 rad/s moves the image by at least f = 40 px/s: 20 px in 0.5 s, so >= 40 steps of 0.5 px.
    assert fine.num_subframes >= 40


def test_simulator_rejects_frames_out_of_order_and_of_the_wrong_shape():
    simulator = EventSimulator(NOISELESS, 4, 5, np.random.default_rng(5))
    with pytest.raises(RuntimeError, match="start"):
        simulator.advance(np.zeros((4, 5)), 10)
    simulator.start(np.zeros((4, 5)), 100)
    with pytest.raises(ValueError, match="after the previous"):
        simulator.advance(np.zeros((4, 5)), 100)
    with pytest.raises(ValueError, match="shape"):
        simulator.advance(np.zeros((5, 4)), 200)


def test_thresholds_have_the_configured_mismatch():
    config = EventConfig(threshold_on=0.3, threshold_off=0.2, threshold_sigma=0.03)
    simulator = EventSimulator(config, 100, 100, np.random.default_rng(6))
    assert simulator.threshold_on.mean() == pytest.approx(0.3, abs=0.002)
    assert simulator.threshold_off.mean() == pytest.approx(0.2, abs=0.002)
    assert simulator.threshold_on.std() == pytest.approx(0.03, rel=0.05)
    assert simulator.threshold_off.min() >= config.threshold_min


def test_a_sequence_cannot_outlast_its_scene():
    scene = Scene((random_plane(),), RigTrajectory.static(), 0.3)
    rngs = {c: np.random.default_rng(i) for i, c in enumerate(("left", "right"))}
    with pytest.raises(ValueError, match="the scene only 0.3 s"):
        simulate_sequence(scene, RIG, GT_TIMES, NOISELESS, MotionConfig(), 0.6, rngs)
    with pytest.raises(ValueError, match="two increasing timestamps"):
        simulate_sequence(scene, RIG, GT_TIMES[:1], NOISELESS, MotionConfig(), 0.6, rngs)


def test_shot_noise_is_rarer_in_bright_pixels():
    config = dataclasses.replace(NOISELESS, shot_noise_rate_hz=50.0, shot_noise_bright_factor=0.25)
    simulator = EventSimulator(config, 10, 20, np.random.default_rng(7))
    frame = np.full((10, 20), np.log(1e-3))  # dark: relative intensity (0.255 + 20) / 275
    frame[:, 10:] = 0.0  # full intensity: a quarter of the dark rate
    simulator.start(frame, 0)
    simulator.advance(frame, 2_000_000)
    events = simulator.noise(2_000_000)
    dark = float((events.x < 10).sum())
    bright = float((events.x >= 10).sum())
    dark_factor = 1 - 0.75 * photoreceptor_intensity(np.log(1e-3))
    assert dark == pytest.approx(50.0 * 2.0 * 100 * dark_factor, rel=0.1)
    assert bright == pytest.approx(50.0 * 2.0 * 100 * 0.25, rel=0.15)


def test_leak_makes_a_static_pixel_fire_on_at_the_leak_rate():
    rate = 5.0
    config = dataclasses.replace(
        NOISELESS, leak_rate_hz=rate, leak_rate_spread=0.0, noise_rate_spread_decades=0.0
    )
    simulator = EventSimulator(config, 8, 8, np.random.default_rng(8))
    frame = np.full((8, 8), -1.0)
    simulator.start(frame, 0)
    events = concatenate([simulator.advance(frame, 10_000 * (i + 1)) for i in range(200)])  # 2 s
    assert np.all(events.p == 1)
    per_pixel = np.bincount(events.y.astype(np.int64) * 8 + events.x, minlength=64)
    # The reference drifts down by one threshold every 1 / rate seconds: 10 events in 2 s, or 9.
    assert set(np.unique(per_pixel)) <= {9, 10, 11}


def photoreceptor_response(cutoff_hz: float, log_level: float) -> np.ndarray:
    """Event times of one pixel whose log intensity steps up by 1 at t = 0 (then stays)."""
    config = dataclasses.replace(
        NOISELESS, photoreceptor_cutoff_hz=cutoff_hz, threshold_on=0.1, threshold_off=0.1
    )
    simulator = EventSimulator(config, 1, 1, np.random.default_rng(9))
    simulator.start(np.full((1, 1), log_level), 0)
    parts = [simulator.advance(np.full((1, 1), log_level + 1.0), 100)]  # the step: within 100 us
    parts += [simulator.advance(np.full((1, 1), log_level + 1.0), 100 + 500 * (i + 1)) for i in range(200)]
    return concatenate(parts).t.astype(float)


def test_the_photoreceptor_low_pass_is_slower_in_the_dark():
    unlimited = photoreceptor_response(0.0, -0.5)
    bright = photoreceptor_response(300.0, 0.0)  # full intensity: tau = 1 / (2 pi 300 Hz) = 0.53 ms
    dim = photoreceptor_response(300.0, np.log(0.01))  # relative intensity 0.082: tau = 6.5 ms
    assert len(unlimited) == len(bright) == len(dim) >= 9
    assert unlimited[-1] <= 100
    # A first-order low-pass reaches 1 - e^-1 of the step after one time constant.
    assert 0.2e3 < np.median(bright) < 1.5e3
    tau_dim = 1e6 / (2 * np.pi * 300.0 * float(photoreceptor_intensity(np.log(0.01))))
    assert np.median(dim) == pytest.approx(tau_dim * np.log(2), rel=0.35)  # half of the events by ln 2 tau


def test_timestamp_jitter_moves_events_by_its_standard_deviation_and_keeps_them_sorted():
    clean = moving_scene(NOISELESS)
    jittered = moving_scene(dataclasses.replace(NOISELESS, timestamp_jitter_us=200.0))
    for camera in ("left", "right"):
        a, b = clean.events[camera], jittered.events[camera]
        assert len(a) == len(b) and np.all(np.diff(b.t) >= 0)
        assert b.t[0] > GT_TIMES[0] and b.t[-1] <= GT_TIMES[-1]
        key = lambda e: np.lexsort((e.t, e.p, e.y, e.x))  # noqa: E731
        shift = b.t[key(b)].astype(float) - a.t[key(a)].astype(float)
        assert 50 < np.median(np.abs(shift)) and np.std(shift) < 300


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("shot_noise_rate_hz", -1.0, r"events.shot_noise_rate_hz must be >= 0, got -1.0"),
        ("leak_rate_hz", -0.1, r"events.leak_rate_hz must be >= 0, got -0.1"),
        ("threshold_on", 0.0, r"events.threshold_on must be > 0, got 0.0"),
        ("threshold_off", -0.2, r"events.threshold_off must be > 0, got -0.2"),
        ("photoreceptor_cutoff_hz", -5.0, r"events.photoreceptor_cutoff_hz must be >= 0"),
        ("timestamp_jitter_us", -1.0, r"events.timestamp_jitter_us must be >= 0"),
        ("shot_noise_bright_factor", 0.0, r"events.shot_noise_bright_factor must be in \(0, 1\]"),
    ],
)
def test_sensor_parameters_out_of_their_physical_range_are_named(field, value, message):
    from evstereo.synthetic import SynthConfigError, get_preset

    events = get_preset("tiny").events
    with pytest.raises(SynthConfigError, match=message):
        dataclasses.replace(events, **{field: value})


def test_the_clean_and_realistic_sensor_presets():
    clean, realistic = sensor_preset("clean"), sensor_preset("realistic")
    assert realistic == EventConfig()
    assert clean.shot_noise_rate_hz == clean.leak_rate_hz == clean.timestamp_jitter_us == 0
    assert clean.photoreceptor_cutoff_hz == 0 and clean.refractory_us == 0 and clean.threshold_sigma == 0
    assert (
        realistic.photoreceptor_cutoff_hz > 0
        and realistic.leak_rate_hz > 0
        and realistic.timestamp_jitter_us > 0
    )
    from evstereo.synthetic import SynthConfigError

    with pytest.raises(
        SynthConfigError, match="unknown sensor preset 'noisy'; known presets: realistic, clean"
    ):
        sensor_preset("noisy")
