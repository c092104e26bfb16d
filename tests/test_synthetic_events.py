"""The event simulator: threshold crossings, polarity, refractory period, noise, time order, bounds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from evstereo.synthetic import (
    EventConfig,
    EventSimulator,
    MotionConfig,
    PlanarSurface,
    RigTrajectory,
    Scene,
    SmoothPath,
    StereoRig,
    simulate_sequence,
)

NOISELESS = EventConfig(
    threshold_sigma=0.0, refractory_us=0.0, background_rate_hz=0.0, hot_pixel_fraction=0.0
)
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


def test_a_static_scene_gives_background_noise_at_the_configured_rate():
    rate, duration = 2.0, 2.0
    data = static_scene(EventConfig(background_rate_hz=rate, hot_pixel_fraction=0.0), duration)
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
    config = EventConfig(
        background_rate_hz=0.0, hot_pixel_fraction=3 / (RIG.height * RIG.width), hot_pixel_rate_hz=hot_rate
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
    """A fronto-parallel plane with white-noise texture (every texel an edge), 400 x 400 texels of 2 cm."""
    texture = np.exp(np.random.default_rng(4).uniform(-2, 0, (400, 400))).astype(np.float32)
    axis_u, axis_v = np.array([1.0, 0, 0]), np.array([0, -1.0, 0])
    return PlanarSurface(
        SmoothPath.fixed([0, 0, depth_m]), axis_u, axis_v, None, texture, 0.02, np.array([199.5, 199.5])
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
    data = moving_scene(EventConfig(background_rate_hz=5.0, hot_pixel_fraction=0.01))
    for events in data.events.values():
        assert len(events) > 2000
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
    refractory = 3_000.0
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
