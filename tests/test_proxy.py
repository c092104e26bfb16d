"""Confident proxy labels: right where they are kept, rejected where matching is ambiguous."""

from __future__ import annotations

import numpy as np
import pytest

from evstereo.config import ConfigError
from evstereo.proxy import ProxyParams, proxy_labels, right_view_volume, zncc_volume

HEIGHT, WIDTH = 40, 96


def textured_pair(disparity: int, seed: int = 0, period: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Event counts (H, W) of a random (or ``period``-periodic) texture and the same shifted left by
    ``disparity`` in the right view, each with independent noise events."""
    rng = np.random.default_rng(seed)
    width = WIDTH + disparity
    if period is None:
        scene = rng.poisson(1.5, (HEIGHT, width)) * (rng.random((HEIGHT, width)) < 0.5)
    else:
        column = (np.arange(width) % period < period // 2).astype(np.int64) * 3
        scene = np.repeat(column[None, :], HEIGHT, axis=0)
    left = scene[:, :WIDTH].copy()  # left pixel x sees scene column x ...
    right = scene[:, disparity : disparity + WIDTH].copy()  # ... and so does right pixel x - disparity
    noise = 0.02
    left += rng.random(left.shape) < noise
    right += rng.random(right.shape) < noise
    return left.astype(np.float32), right.astype(np.float32)


def test_kept_labels_recover_the_disparity():
    left, right = textured_pair(disparity=7)
    labels = proxy_labels(left, right, max_disparity=24)
    kept = labels.valid
    assert labels.density > 0.3
    error = np.abs(labels.disparity[kept] - 7)
    assert error.max() <= 1.0 and np.median(error) < 0.15
    assert np.all(labels.confidence[kept] > 0) and np.all(labels.confidence[kept] <= 1)
    assert np.all(labels.confidence[~kept] == 0) and np.all(np.isnan(labels.disparity[~kept]))
    # Where the right view cannot hold the match (the first columns), nothing is kept.
    assert not kept[:, :7].any()


def test_a_periodic_texture_is_rejected_by_the_uniqueness_test():
    left, right = textured_pair(disparity=5, period=8)
    # Only near the left border, where a single period lies in the search range, is a match unique.
    assert proxy_labels(left, right, max_disparity=24).density < 0.1
    loose = ProxyParams(uniqueness=1.0, agreement=100.0, lr_tolerance=100.0)
    assert proxy_labels(left, right, max_disparity=24, params=loose).density > 0.3


def test_pixels_without_events_get_no_label():
    left, right = textured_pair(disparity=4)
    left[:, 40:60] = 0
    labels = proxy_labels(left, right, max_disparity=24)
    assert not labels.valid[:, 40:60].any()
    # Positive control: the textured columns either side, clear of the blank by the matching
    # window, do get labels (a matcher that labelled nothing would pass the line above).
    assert labels.valid[:, 10:30].mean() > 0.3 and labels.valid[:, 70:90].mean() > 0.3


def test_the_right_view_volume_matches_the_other_way():
    left, right = textured_pair(disparity=3, seed=1)
    volume = zncc_volume(left, right, 8, 2)
    right_volume = right_view_volume(volume)
    # Left pixel x with right pixel x - d is right pixel x - d with left pixel (x - d) + d.
    np.testing.assert_array_equal(right_volume[3, :, 10:50], volume[3, :, 13:53])
    assert np.nanargmax(np.where(np.isfinite(volume[:, 20, 40]), volume[:, 20, 40], -2)) == 3


def test_bad_input_is_refused():
    left, right = textured_pair(disparity=2)
    with pytest.raises(ValueError, match="left counts are"):
        proxy_labels(left, right[:, :-1], 16)
    with pytest.raises(ValueError, match="max_disparity"):
        proxy_labels(left, right, 0)
    with pytest.raises(ConfigError, match="proxy radii"):
        ProxyParams(radii=(5, 2))
    with pytest.raises(ConfigError, match="uniqueness"):
        ProxyParams(uniqueness=0.0)
