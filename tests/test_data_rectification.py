"""The lookup-table rectification of the data pipeline equals the event core's ``rectify_events``."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import random_events
from evstereo.data import RectifyLookup
from evstereo.events import identity_rectify_map, load_rectify_map, rectify_events


def assert_same(a, b):
    assert a.equals(b) and a.dropped_outside == b.dropped_outside


def test_equal_to_rectify_events_on_a_random_map_with_outside_nan_and_half_pixels():
    height, width = 30, 40
    rng = np.random.default_rng(0)
    jitter = rng.uniform(-3, 3, (height, width, 2)).astype(np.float32)
    rectify_map = identity_rectify_map(height, width) + jitter
    rectify_map[::7, ::5, 0] = np.float32(2.5)  # exactly half a pixel: rounding ties
    rectify_map[3, 4] = (np.nan, 1.0)
    rectify_map[5, 6] = (1e9, -1e9)
    events = random_events(20_000, height, width, seed=1)
    rectified = RectifyLookup(rectify_map).apply(events)
    assert rectified.dropped_outside > 0
    assert_same(rectified, rectify_events(events, rectify_map))


def test_equal_on_a_smaller_rectified_image():
    rectify_map = identity_rectify_map(20, 30) * np.float32(1.1)
    events = random_events(5_000, 20, 30, seed=2)
    assert_same(RectifyLookup(rectify_map, 18, 25).apply(events), rectify_events(events, rectify_map, 18, 25))


@pytest.mark.parametrize("side", ["left", "right"])
def test_equal_on_the_real_dsec_maps(shared_data, side):
    rectify_map = load_rectify_map(shared_data / "dsec_calibration" / f"rectify_map_{side}.h5")
    events = random_events(300_000, 480, 640, seed=3)
    lookup = RectifyLookup(rectify_map)
    assert not lookup.is_identity
    assert_same(lookup.apply(events), rectify_events(events, rectify_map))


def test_identity_map_is_detected_and_returns_the_events_unchanged():
    events = random_events(1_000, 12, 16)
    lookup = RectifyLookup(identity_rectify_map(12, 16))
    assert lookup.is_identity and lookup.apply(events) is events
    assert not RectifyLookup(identity_rectify_map(12, 16), 12, 15).is_identity


def test_empty_events_and_size_mismatch():
    lookup = RectifyLookup(identity_rectify_map(12, 16) + np.float32(1))
    empty = random_events(0, 12, 16)
    assert len(lookup.apply(empty)) == 0
    with pytest.raises(ValueError, match="rectify map is 12x16"):
        lookup.apply(random_events(10, 12, 15))
