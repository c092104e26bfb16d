"""The per-pixel event window (``events_per_pixel``) and the density augmentation of training windows."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import random_events
from evstereo.config import ConfigError, apply_overrides
from evstereo.data import DataConfig, DsecStereo, RepresentationConfig, StereoEventSource
from evstereo.data.config import DEFAULT_NUM_EVENTS
from evstereo.data.density import DensityDraw, density_augmented_representation, draw_density
from evstereo.events import InMemoryEventSource


def source_of(height: int, width: int, n: int = 20_000, seed: int = 0) -> StereoEventSource:
    left = InMemoryEventSource(random_events(n, height, width, seed), "left")
    right = InMemoryEventSource(random_events(n, height, width, seed + 1), "right")
    return StereoEventSource(left, right)


def test_which_window_is_in_force():
    assert RepresentationConfig().events_for(480, 640) == DEFAULT_NUM_EVENTS
    assert RepresentationConfig(events_per_pixel=0.5).events_for(20, 30) == 300
    assert RepresentationConfig(events_per_pixel=0.5).events_for(40, 60) == 1200
    # An explicit num_events wins over events_per_pixel.
    assert RepresentationConfig(num_events=77, events_per_pixel=0.5).events_for(40, 60) == 77
    assert RepresentationConfig(events_per_pixel=1e-6).events_for(2, 2) == 1
    described = RepresentationConfig(events_per_pixel=0.5).describe_window(40, 60)
    assert "1200-event" in described and "events_per_pixel 0.5" in described
    assert "(num_events)" in RepresentationConfig(num_events=77, events_per_pixel=0.5).describe_window(4, 6)


def test_override_of_num_events_wins_over_a_per_pixel_config():
    config = DataConfig(representation=RepresentationConfig(events_per_pixel=1.0))
    overridden = apply_overrides(config, ["representation.num_events=500"])
    assert overridden.representation.events_for(100, 100) == 500


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"events_per_pixel": 0.0}, "events_per_pixel"),
        ({"events_per_pixel": -1.0}, "events_per_pixel"),
        ({"events_per_pixel": 1e6}, "events_per_pixel"),
        ({"num_events": 0}, "num_events"),
    ],
)
def test_bad_window_sizes_are_refused(changes, field):
    with pytest.raises(ConfigError, match=f"representation.{field}"):
        RepresentationConfig(**changes)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"density_jitter": (1.5, 1.0)}, "density_jitter"),
        ({"density_jitter": (0.0, 1.0)}, "density_jitter"),
        ({"density_jitter": (1.0, 100.0)}, "density_jitter"),
        ({"event_dropout": 1.0}, "event_dropout"),
        ({"event_dropout": -0.1}, "event_dropout"),
    ],
)
def test_bad_density_augmentation_is_refused(changes, field):
    with pytest.raises(ConfigError, match=f"data.{field}"):
        DataConfig(**changes)


def test_per_pixel_window_follows_the_rectified_size():
    rep = RepresentationConfig(events_per_pixel=0.5)
    for height, width in ((20, 30), (40, 60)):
        left, right = source_of(height, width).windows(40_000, rep)
        expected = round(0.5 * height * width)
        # Both windows are clipped to the span both cover, so each holds at most N_e and close to it.
        assert max(len(left), len(right)) == expected
        assert min(len(left), len(right)) > 0.75 * expected


def test_density_draws_cover_their_ranges_and_are_reproducible():
    config = DataConfig(density_jitter=(0.5, 2.0), event_dropout=0.4)
    draws = [draw_density(config, torch.Generator().manual_seed(seed)) for seed in range(200)]
    scales = np.array([d.scale for d in draws])
    drops = np.array([[d.drop_left, d.drop_right] for d in draws])
    assert 0.5 <= scales.min() < 0.6 and 1.8 < scales.max() <= 2.0
    assert 0 <= drops.min() < 0.05 and 0.35 < drops.max() <= 0.4
    assert not np.allclose(drops[:, 0], drops[:, 1])  # the cameras are independent
    again = draw_density(config, torch.Generator().manual_seed(3))
    assert again == draws[3]


def test_density_augmented_window_scales_and_drops_per_camera():
    source = source_of(20, 30)
    rep = RepresentationConfig(num_channels=4, events_per_pixel=1.0)
    plain = density_augmented_representation(source, 40_000, rep, DensityDraw())
    bigger = density_augmented_representation(source, 40_000, rep, DensityDraw(scale=2.0))
    assert max(plain.left_events, plain.right_events) == 600
    assert max(bigger.left_events, bigger.right_events) == 1200
    dropped = density_augmented_representation(source, 40_000, rep, DensityDraw(drop_left=0.5, seed=1))
    assert 0.4 < dropped.left_events / plain.left_events < 0.6
    assert dropped.right_events == plain.right_events
    np.testing.assert_array_equal(dropped.right_code, plain.right_code)
    assert not np.array_equal(dropped.left_code, plain.left_code)


def test_training_samples_get_density_augmentation(tiny_tree):
    options = dict(crop=None, representation={"events_per_pixel": 0.6, "num_channels": 4})
    plain = DsecStereo(tiny_tree, "ablation_train", augment=True, vflip_probability=0.0, **options)
    jittered = DsecStereo(
        tiny_tree,
        "ablation_train",
        augment=True,
        vflip_probability=0.0,
        density_jitter=(0.5, 2.0),
        event_dropout=0.5,
        **options,
    )
    for dataset in (plain, jittered):
        dataset.augmentation_seed = 0
    evaluation = DsecStereo(tiny_tree, "ablation_train", augment=False, **options)
    torch.testing.assert_close(plain[0]["left_mes"], evaluation[0]["left_mes"])
    first, again = jittered[0], jittered[0]
    torch.testing.assert_close(first["left_mes"], again["left_mes"])  # a function of (seed, epoch, index)
    assert not torch.equal(first["left_mes"], plain[0]["left_mes"])
    torch.testing.assert_close(first["disparity"], plain[0]["disparity"])
    # The same settings without augmentation draw nothing: evaluation sees the plain window.
    unaugmented = DsecStereo(
        tiny_tree, "ablation_train", augment=False, density_jitter=(0.5, 2.0), event_dropout=0.5, **options
    )
    torch.testing.assert_close(unaugmented[0]["left_mes"], evaluation[0]["left_mes"])
