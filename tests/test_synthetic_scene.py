"""Scenes, textures, motion, rig calibration, presets and parameter checks of the synthetic generator."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from evstereo.calibration import StereoCalibration
from evstereo.config import apply_overrides
from evstereo.synthetic import (
    PATTERNS,
    PRESET_NAMES,
    SceneError,
    SmoothPath,
    StereoRig,
    SynthConfigError,
    cam_to_cam_yaml,
    get_preset,
    ground_truth_disparity,
    make_texture,
    render_view,
)
from evstereo.synthetic.config import SynthConfig
from evstereo.synthetic.families.planes import random_outline, sample_scene
from evstereo.synthetic.primitives import inside_star_polygon


@pytest.mark.parametrize("pattern", PATTERNS)
def test_textures_are_unit_range_float32_and_reproducible(pattern):
    a = make_texture(np.random.default_rng(0), 90, 120, 4.0, 0.2, pattern=pattern)
    b = make_texture(np.random.default_rng(0), 90, 120, 4.0, 0.2, pattern=pattern)
    assert a.shape == (90, 120) and a.dtype == np.float32
    assert 0.0 <= a.min() and a.max() <= 1.0 and a.std() > 0.05
    np.testing.assert_array_equal(a, b)


def orientation_energy(image: np.ndarray, bins: int = 8) -> np.ndarray:
    """Share of the gradient energy in each of ``bins`` edge orientations over [0, pi)."""
    gx = cv2.Sobel(image, cv2.CV_64F, 1, 0)
    gy = cv2.Sobel(image, cv2.CV_64F, 0, 1)
    angle = np.mod(np.arctan2(gy, gx), np.pi)
    energy = np.bincount(
        (angle / np.pi * bins).astype(int).clip(0, bins - 1).ravel(), (gx**2 + gy**2).ravel(), bins
    )
    return energy / energy.sum()


@pytest.mark.parametrize("pattern", ["noise", "checkers", "blobs", "lines"])
def test_non_periodic_textures_have_edges_of_every_orientation(pattern):
    texture = make_texture(np.random.default_rng(1), 200, 200, 4.0, 0.0, pattern=pattern)
    assert orientation_energy(texture).min() > 0.04


def test_weak_regions_have_low_contrast_over_about_the_requested_fraction():
    rng_a, rng_b = np.random.default_rng(2), np.random.default_rng(2)
    strong = make_texture(rng_a, 300, 300, 3.0, 0.0, pattern="noise")
    weakened = make_texture(rng_b, 300, 300, 3.0, 0.3, pattern="noise")
    reduced = np.abs(weakened - 0.5) < 0.5 * np.abs(strong - 0.5) - 1e-6
    assert 0.2 < reduced[np.abs(strong - 0.5) > 0.1].mean() < 0.45


def test_make_texture_rejects_an_unknown_pattern():
    with pytest.raises(ValueError, match="pattern must be one of"):
        make_texture(np.random.default_rng(0), 10, 10, 2.0, 0.0, pattern="plaid")


@pytest.mark.parametrize("polygon", [True, False])
def test_random_outlines_are_star_shaped_and_the_inside_test_agrees_with_opencv(polygon):
    rng = np.random.default_rng(3)
    for _ in range(20):
        outline = random_outline(rng, 1.0, polygon)
        angles = np.arctan2(outline[:, 1], outline[:, 0])
        assert np.all(np.diff(angles) > 0) and np.all(np.diff(np.r_[angles, angles[0] + 2 * np.pi]) < np.pi)
        points = rng.uniform(-1.2, 1.2, (500, 2))
        ours = inside_star_polygon(outline, points[:, 0], points[:, 1])
        contour = outline.astype(np.float32).reshape(-1, 1, 2)
        distance = np.array([cv2.pointPolygonTest(contour, (float(x), float(y)), True) for x, y in points])
        clear = np.abs(distance) > 1e-4
        np.testing.assert_array_equal(ours[clear], distance[clear] > 0)
        assert inside_star_polygon(outline, np.zeros(1), np.zeros(1))[0]


def test_smooth_path_respects_its_speed_bound_and_passes_through_its_point():
    rng = np.random.default_rng(4)
    max_speed = np.array([1.0, 0.5, 0.2])
    path = SmoothPath.random(rng, max_speed, (0.5, 2.0), through=[1.0, 2.0, 3.0], at_time_s=0.7)
    np.testing.assert_allclose(path.at(0.7), [1.0, 2.0, 3.0])
    times = np.linspace(0, 3, 3001)
    speed = np.abs(np.diff(np.array([path.at(t) for t in times]), axis=0)) / np.diff(times)[:, None]
    assert np.all(speed <= max_speed + 1e-3) and np.all(speed.max(axis=0) > 0.2 * max_speed)


@pytest.mark.parametrize("preset", ["tiny", "demo"])
def test_sampled_scenes_stay_in_the_disparity_range_and_the_background_fills_both_views(preset):
    config = get_preset(preset)
    rig = StereoRig.from_config(config.rig)
    d_min, d_max = config.planes.disparity_range_px
    for seed in range(3):
        scene = sample_scene(np.random.default_rng(seed), rig, config.planes, config.motion, 2.0)
        low, high = config.planes.num_objects
        assert low + 1 <= len(scene.surfaces) <= high + 1
        for t in np.linspace(0, 2.0, 5):
            for camera in ("left", "right"):
                assert np.all(render_view(scene, rig, camera, t, with_intensity=False).surface >= 0)
            disparity = ground_truth_disparity(scene, rig, t)
            valid = disparity[disparity > 0]
            assert valid.size > 0.8 * disparity.size
            assert d_min - 1e-4 <= valid.min() and valid.max() <= d_max + 1e-4


def test_texture_features_have_the_same_image_size_at_every_depth():
    config = get_preset("demo")
    rig = StereoRig.from_config(config.rig)
    scene = sample_scene(np.random.default_rng(5), rig, config.planes, config.motion, 2.0)
    rotation, centre = scene.rig_motion.pose(1.0)
    for surface in scene.surfaces:
        depth = ((surface.path.at(1.0) - centre) @ rotation)[2]
        assert surface.texel_m * rig.focal_px / depth == pytest.approx(1.0, rel=1e-9)


def test_an_impossible_disparity_range_is_reported():
    config = apply_overrides(
        get_preset("tiny"),
        [
            "planes.disparity_range_px=[2.0, 2.2]",
            "planes.background_disparity_px=[2.0, 2.2]",
            "planes.object_disparity_px=[2.0, 2.2]",
            "motion.ego_speed_mps=[0.0, 0.0, 5.0]",
        ],
    )
    rig = StereoRig.from_config(config.rig)
    with pytest.raises(SceneError, match="disparity_range_px"):
        sample_scene(np.random.default_rng(0), rig, config.planes, config.motion, 2.0)


def test_cam_to_cam_yaml_gives_the_rig_back_through_the_calibration_reader(tmp_path):
    rig = StereoRig(height=144, width=192, focal_px=175.0, baseline_m=0.6)
    path = tmp_path / "cam_to_cam.yaml"
    path.write_text(cam_to_cam_yaml(rig))
    calibration = StereoCalibration.from_dsec_yaml(path)
    assert calibration.focal_px == pytest.approx(175.0)
    assert calibration.baseline_m == pytest.approx(0.6)
    assert calibration.focal_baseline == pytest.approx(105.0)
    np.testing.assert_allclose(
        calibration.left.rect_camera_matrix, [[175, 0, 95.5], [0, 175, 71.5], [0, 0, 1]]
    )
    assert (calibration.left.height, calibration.left.width) == (144, 192)
    np.testing.assert_allclose(calibration.right.rect_rotation, np.eye(3))
    np.testing.assert_allclose(calibration.left.distortion, 0)
    assert calibration.depth_from_disparity(np.array([10.5]))[0] == pytest.approx(10.0)


def test_presets_are_valid_and_sized_as_documented():
    assert PRESET_NAMES == ("tiny", "demo", "dsec")
    for name in PRESET_NAMES:
        assert get_preset(name).name == name
    dsec = get_preset("dsec")
    assert (dsec.rig.height, dsec.rig.width) == (480, 640)
    assert dsec.rig.focal_px * dsec.rig.baseline_m == pytest.approx(350, rel=0.01)
    assert dsec.planes.disparity_range_px[1] == 100
    demo = get_preset("demo")
    assert demo.rig.height % 48 == 0 and demo.rig.width % 48 == 0
    assert demo.planes.disparity_range_px == (2.0, 40.0)
    tiny = get_preset("tiny")
    assert tiny.rig.height * tiny.rig.width <= 64 * 64 and tiny.dataset.frames_per_sequence <= 5


def test_presets_are_frozen_and_unknown_presets_are_named():
    with pytest.raises(dataclasses.FrozenInstanceError):
        get_preset("demo").rig.width = 1
    assert get_preset("demo").rig.width == 192
    with pytest.raises(SynthConfigError, match=r"unknown synthetic preset 'kitti'.*tiny, demo, dsec"):
        get_preset("kitti")


@pytest.mark.parametrize(
    ("section", "field", "value", "message"),
    [
        ("events", "threshold_on", -0.1, r"events.threshold_on must be > 0, got -0.1"),
        ("events", "threshold_on", 0.005, r"events.threshold_on must be >= events.threshold_min"),
        ("families", "driving", -1.0, r"families.driving must be >= 0, got -1.0"),
        ("driving", "speed_mps", (5.0, 2.0), r"driving.speed_mps must be a \(low, high\) pair"),
        ("driving", "hood_fraction", 0.9, r"driving.hood_fraction must be in \[0, 0.4\], got 0.9"),
        ("driving", "sky_distance_m", (100.0, 1e7), r"driving.sky_distance_m must be near enough"),
        ("indoor", "baseline_m", 0.0, r"indoor.baseline_m must be > 0, got 0.0"),
        (
            "flying",
            "object_disparity_px",
            (2.0, 50.0),
            r"flying.object_disparity_px must be at most max_disparity_px",
        ),
        (
            "appearance",
            "texture_models",
            (0.0, 0.0, 0.0, 0.0),
            r"appearance.texture_models must be weights that sum",
        ),
        ("events", "noise_on_fraction", 1.5, r"events.noise_on_fraction must be in \[0, 1\]"),
        ("events", "refractory_us", -1.0, r"events.refractory_us must be >= 0"),
        (
            "planes",
            "disparity_range_px",
            (1.0, 70.0),
            r"planes.disparity_range_px must be below the image width",
        ),
        (
            "planes",
            "disparity_range_px",
            (5.0, 2.0),
            r"planes.disparity_range_px must be a \(low, high\) pair",
        ),
        ("planes", "object_disparity_px", (0.5, 10.0), r"planes.object_disparity_px must be inside"),
        ("planes", "background_max_slant_deg", 75.0, r"planes.background_max_slant_deg must be in \[0, 60\)"),
        ("rig", "focal_px", 0.0, r"rig.focal_px must be > 0"),
        ("rig", "height", 8, r"rig.height/rig.width must be at least 16"),
        ("motion", "max_subframe_shift_px", 3.0, r"motion.max_subframe_shift_px must be in \(0, 2\]"),
        ("motion", "ego_speed_mps", (1.0, -1.0, 0.0), r"motion.ego_speed_mps must be >= 0"),
        ("dataset", "frames_per_sequence", 1, r"dataset.frames_per_sequence must be >= 2"),
        ("dataset", "num_train_sequences", 0, None),
        (
            "appearance",
            "optical_blur_sigma_px",
            float("nan"),
            r"appearance.optical_blur_sigma_px must be finite",
        ),
    ],
)
def test_bad_parameters_are_named(section, field, value, message):
    config = get_preset("tiny")

    def changed() -> SynthConfig:
        part = dataclasses.replace(getattr(config, section), **{field: value})
        return dataclasses.replace(config, **{section: part})

    if message is None:  # a value that is fine on its own
        assert getattr(getattr(changed(), section), field) == value
        return
    with pytest.raises(SynthConfigError, match=message):
        changed()


def test_a_data_set_needs_at_least_one_sequence():
    with pytest.raises(
        SynthConfigError, match="num_train_sequences \\+ dataset.num_test_sequences must be >= 1"
    ):
        apply_overrides(get_preset("tiny"), ["dataset.num_train_sequences=0", "dataset.num_test_sequences=0"])


def test_a_mixture_whose_weights_do_not_sum_to_a_positive_number_is_refused():
    from evstereo.synthetic import FamilyWeights

    with pytest.raises(
        SynthConfigError, match=r"families must be weights that sum to a positive number, got \{'planes': 0.0"
    ):
        FamilyWeights(planes=0.0, flying=0.0, driving=0.0, indoor=0.0)
    with pytest.raises(
        SynthConfigError,
        match=r"unknown scene family 'kitchen'; known families: planes, flying, driving, indoor",
    ):
        FamilyWeights.only("indoor", "kitchen")


def test_an_unknown_family_in_a_config_file_or_override_is_named():
    from evstereo.config import ConfigError, apply_overrides, from_dict
    from evstereo.synthetic import SynthConfig

    with pytest.raises(ConfigError, match=r"unknown config key 'families.kitchen'; known keys: driving"):
        from_dict(SynthConfig, {"families": {"kitchen": 1.0}})

    with pytest.raises(
        ConfigError,
        match=r"unknown config key 'families.kitchen'.*known keys here: driving, flying, indoor, planes",
    ):
        apply_overrides(get_preset("tiny"), ["families.kitchen=1"])
