"""The sections of the synthetic generator's configuration that every scene family shares.

Units are in the field names: ``_px`` pixels, ``_m`` metres, ``_s`` seconds, ``_us`` microseconds,
``_hz`` per second (per pixel for noise rates), ``_deg`` degrees, ``_dps`` degrees per second,
``_mps`` metres per second. A ``(low, high)`` pair is the range a value is drawn from, uniformly
unless its docstring says otherwise. Log intensity is natural log. The source of each default is
in its docstring or in ``docs/synthetic.md``. Every section is a frozen dataclass that checks its
values when it is built (:mod:`evstereo.synthetic.checks`); the whole configuration, with the
families' sections, is :class:`evstereo.synthetic.config.SynthConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass

from evstereo.config import quoted
from evstereo.limits import MAX_FRAMES_PER_SEQUENCE, MAX_IMAGE_SIDE, MAX_SYNTHETIC_SEQUENCES
from evstereo.synthetic.checks import (
    SynthConfigError,
    check_finite,
    fail,
    fraction,
    non_negative,
    positive,
    value_range,
)

TEXTURE_MODELS = ("pattern", "dead_leaves", "power_law", "photo")


@dataclass(frozen=True)
class RigConfig:
    """A rectified stereo pair of event cameras: identical pinhole cameras, right one ``baseline_m`` to the right.

    The principal point is the image centre, ``((width - 1) / 2, (height - 1) / 2)``. The ``indoor``
    family replaces the baseline by its own (a hand-held rig).
    """

    height: int = 144
    width: int = 192
    focal_px: float = 175.0
    baseline_m: float = 0.6

    def __post_init__(self):
        check_finite(self, "rig.")
        if not (16 <= self.height <= MAX_IMAGE_SIDE and 16 <= self.width <= MAX_IMAGE_SIDE):
            fail(
                "rig.height/rig.width",
                (self.height, self.width),
                f"at least 16 pixels each and at most {MAX_IMAGE_SIDE}",
            )
        positive("rig.focal_px", self.focal_px)
        positive("rig.baseline_m", self.baseline_m)


@dataclass(frozen=True)
class AppearanceConfig:
    """Textures, light and the lens, shared by every family.

    Attributes:
        texture_scale_px: size of the texture features in pixels where a surface is placed (log-uniform).
        texture_models: weights of the texture models ``pattern`` (stripes, checkers, blobs, lines,
            noise), ``dead_leaves``, ``power_law`` (1/f^alpha noise) and ``photo`` (bundled photographs).
        power_law_alpha: exponent of the 1/f^alpha spectrum (natural images: about 2).
        weak_texture_fraction: probability that a surface is weakly textured all over.
        weak_region_fraction: fraction of every texture's area where its contrast is reduced to 15 %.
        log_contrast: peak-to-peak log-intensity amplitude of a textured surface.
        weak_log_contrast: the same for a weakly textured surface.
        mean_log_intensity: mean log intensity of a surface (1 = the sensor's full scale).
        shading: strength (0 flat, 1 fully Lambertian) of the orientation shading of solid objects.
        dim_scene_fraction, dim_log_gain: share of scenes lit dimly, and their log gain (the
            photoreceptor's bandwidth falls with the light, so dim scenes smear).
        flicker_fraction, flicker_hz, flicker_log_amplitude: share of scenes whose light flickers
            (a sinusoid of the log gain).
        exposure_step_fraction, exposure_log_step, exposure_ramp_s: share of scenes with one sudden
            change of brightness (either sign) and its size and duration.
        optical_blur_sigma_px: Gaussian blur of the rendered linear intensity (lens point-spread function).
    """

    texture_scale_px: tuple[float, float] = (1.5, 12.0)
    texture_models: tuple[float, float, float, float] = (0.35, 0.25, 0.15, 0.25)
    power_law_alpha: tuple[float, float] = (1.6, 2.4)
    weak_texture_fraction: float = 0.15
    weak_region_fraction: float = 0.2
    log_contrast: tuple[float, float] = (0.6, 2.0)
    weak_log_contrast: tuple[float, float] = (0.04, 0.15)
    mean_log_intensity: tuple[float, float] = (-2.0, -0.5)
    shading: tuple[float, float] = (0.4, 0.9)
    dim_scene_fraction: float = 0.15
    dim_log_gain: tuple[float, float] = (-3.5, -1.5)
    flicker_fraction: float = 0.1
    flicker_hz: tuple[float, float] = (1.0, 8.0)
    flicker_log_amplitude: tuple[float, float] = (0.05, 0.3)
    exposure_step_fraction: float = 0.1
    exposure_log_step: tuple[float, float] = (0.2, 0.7)
    exposure_ramp_s: tuple[float, float] = (0.002, 0.02)
    optical_blur_sigma_px: float = 0.6

    def __post_init__(self):
        check_finite(self, "appearance.")
        value_range("appearance.texture_scale_px", self.texture_scale_px, 0)
        if len(self.texture_models) != len(TEXTURE_MODELS) or any(w < 0 for w in self.texture_models):
            fail(
                "appearance.texture_models",
                self.texture_models,
                f"{len(TEXTURE_MODELS)} weights >= 0 {TEXTURE_MODELS}",
            )
        if not sum(self.texture_models) > 0:
            fail("appearance.texture_models", self.texture_models, "weights that sum to a positive number")
        value_range("appearance.power_law_alpha", self.power_law_alpha, 0)
        for name in ("log_contrast", "weak_log_contrast", "mean_log_intensity", "dim_log_gain", "shading"):
            value_range(f"appearance.{name}", getattr(self, name))
        non_negative("appearance.log_contrast", self.log_contrast[0])
        non_negative("appearance.weak_log_contrast", self.weak_log_contrast[0])
        non_negative("appearance.shading", self.shading[0])
        if self.shading[1] > 1:
            fail("appearance.shading", self.shading, "a range inside [0, 1]")
        for name in (
            "weak_texture_fraction",
            "dim_scene_fraction",
            "flicker_fraction",
            "exposure_step_fraction",
        ):
            fraction(f"appearance.{name}", getattr(self, name))
        if not 0 <= self.weak_region_fraction < 1:
            fail("appearance.weak_region_fraction", self.weak_region_fraction, "in [0, 1)")
        value_range("appearance.flicker_hz", self.flicker_hz, 0)
        value_range("appearance.flicker_log_amplitude", self.flicker_log_amplitude)
        non_negative("appearance.flicker_log_amplitude", self.flicker_log_amplitude[0])
        value_range("appearance.exposure_log_step", self.exposure_log_step)
        non_negative("appearance.exposure_log_step", self.exposure_log_step[0])
        value_range("appearance.exposure_ramp_s", self.exposure_ramp_s, 0)
        non_negative("appearance.optical_blur_sigma_px", self.optical_blur_sigma_px)


@dataclass(frozen=True)
class MotionConfig:
    """Motion of the rig and objects of the ``planes`` and ``flying`` families, and how finely time is sampled.

    Each translation axis and each rotation axis moves as ``drift + sinusoid``: a constant velocity plus
    an oscillation whose period is drawn from ``motion_period_s``; its speed never exceeds the maximum.

    Attributes:
        ego_speed_mps: largest rig speed along its (x right, y down, z forward) axes.
        ego_angular_speed_dps: largest rig angular speed about its x (pitch), y (yaw), z (roll) axes.
        motion_period_s: range of the oscillation periods.
        moving_object_fraction: probability that an object moves by itself.
        object_speed_px_s: largest image speed of a moving ``planes`` object along each image axis,
            drawn per object independently of its depth; objects move parallel to the world's x-y plane.
        max_subframe_shift_px: no visible surface point moves further than this between two rendered
            sub-frames (the adaptive sampling of ESIM).
        max_subframe_log_change: the global light changes by at most this (log) between sub-frames.
        max_subframe_interval_us: longest time between two sub-frames, even in a static scene.
    """

    ego_speed_mps: tuple[float, float, float] = (1.0, 0.4, 0.3)
    ego_angular_speed_dps: tuple[float, float, float] = (6.0, 12.0, 4.0)
    motion_period_s: tuple[float, float] = (0.5, 2.5)
    moving_object_fraction: float = 0.7
    object_speed_px_s: tuple[float, float] = (15.0, 80.0)
    max_subframe_shift_px: float = 1.0
    max_subframe_log_change: float = 0.05
    max_subframe_interval_us: int = 10_000

    def __post_init__(self):
        check_finite(self, "motion.")
        for name in ("ego_speed_mps", "ego_angular_speed_dps"):
            for value in getattr(self, name):
                non_negative(f"motion.{name}", value)
        value_range("motion.motion_period_s", self.motion_period_s, 0)
        fraction("motion.moving_object_fraction", self.moving_object_fraction)
        value_range("motion.object_speed_px_s", self.object_speed_px_s)
        non_negative("motion.object_speed_px_s", self.object_speed_px_s[0])
        if not 0 < self.max_subframe_shift_px <= 2:
            fail("motion.max_subframe_shift_px", self.max_subframe_shift_px, "in (0, 2]")
        if not 0 < self.max_subframe_log_change <= 0.5:
            fail("motion.max_subframe_log_change", self.max_subframe_log_change, "in (0, 0.5]")
        if not 1 <= self.max_subframe_interval_us <= 100_000:
            fail("motion.max_subframe_interval_us", self.max_subframe_interval_us, "in [1, 100000]")


@dataclass(frozen=True)
class EventConfig:
    """The event camera pixel (the ESIM / v2e model) and its noise; the defaults are the ``realistic`` sensor.

    Sources: v2e (Hu, Liu, Delbruck, "v2e: From Video Frames to Realistic DVS Events", CVPRW 2021;
    the ``v2e`` command's defaults and its ``EventEmulator``), ESIM (Rebecq, Gehrig, Scaramuzza,
    CoRL 2018). The ``clean`` sensor (:data:`SENSOR_PRESETS`) turns every non-ideality off.

    Attributes:
        threshold_on, threshold_off: mean contrast thresholds (log intensity) of ON and OFF events
            (v2e: 0.2 and 0.2).
        threshold_sigma: pixel-to-pixel standard deviation of both thresholds (v2e: 0.03).
        threshold_min: thresholds are clipped from below to this value (v2e: 0.01).
        refractory_us: after an event a pixel is blind for this long; its reference level is then
            reset to the log intensity at the end of the period (v2e: 0.5 ms).
        photoreceptor_cutoff_hz: 3 dB cutoff of the photoreceptor's first-order low-pass at full
            intensity; it scales with intensity as in v2e, ``cutoff * (255 I + 20) / 275`` for
            intensity ``I`` in [0, 1], so dim pixels smear (v2e: 300 Hz). 0: unlimited bandwidth.
        leak_rate_hz: rate of leak events (the reference drifts down by ``threshold_on`` at this rate:
            ON events in a static scene; v2e's emulator: 0.1 Hz).
        leak_rate_spread: relative pixel-to-pixel spread of the leak rate (v2e: 0.1).
        shot_noise_rate_hz: mean rate of shot-noise events per pixel in the dark; bright pixels have
            ``shot_noise_bright_factor`` of it (v2e: rate falls linearly to 0.25 at full intensity).
            Our default 0.2 Hz lies between v2e's good-light default (0.001 Hz) and its noisy setting.
        shot_noise_bright_factor: see above (v2e: 0.25).
        noise_rate_spread_decades: standard deviation of log10 of the per-pixel noise rates (v2e: 0.1).
        noise_on_fraction: fraction of shot-noise and hot-pixel events that are ON.
        hot_pixel_fraction: fraction of pixels that are hot; hot_pixel_rate_hz: their rate (Prophesee
            calls a pixel hot at 100x the median rate; the fraction is our choice).
        timestamp_jitter_us: standard deviation of a Gaussian jitter of every timestamp (our choice:
            the order of the latency spread of a pixel in good light).
    """

    threshold_on: float = 0.2
    threshold_off: float = 0.2
    threshold_sigma: float = 0.03
    threshold_min: float = 0.01
    refractory_us: float = 500.0
    photoreceptor_cutoff_hz: float = 300.0
    leak_rate_hz: float = 0.1
    leak_rate_spread: float = 0.1
    shot_noise_rate_hz: float = 0.2
    shot_noise_bright_factor: float = 0.25
    noise_rate_spread_decades: float = 0.1
    noise_on_fraction: float = 0.5
    hot_pixel_fraction: float = 1e-4
    hot_pixel_rate_hz: float = 100.0
    timestamp_jitter_us: float = 50.0

    def __post_init__(self):
        check_finite(self, "events.")
        positive("events.threshold_min", self.threshold_min)
        for name in ("threshold_on", "threshold_off"):
            value = getattr(self, name)
            positive(f"events.{name}", value)
            if not value >= self.threshold_min:
                fail(f"events.{name}", value, f">= events.threshold_min ({self.threshold_min})")
        for name in (
            "threshold_sigma",
            "refractory_us",
            "photoreceptor_cutoff_hz",
            "leak_rate_hz",
            "shot_noise_rate_hz",
            "noise_rate_spread_decades",
            "hot_pixel_rate_hz",
            "timestamp_jitter_us",
        ):
            non_negative(f"events.{name}", getattr(self, name))
        if not 0 <= self.leak_rate_spread < 1:
            fail("events.leak_rate_spread", self.leak_rate_spread, "in [0, 1)")
        if not 0 < self.shot_noise_bright_factor <= 1:
            fail("events.shot_noise_bright_factor", self.shot_noise_bright_factor, "in (0, 1]")
        fraction("events.noise_on_fraction", self.noise_on_fraction)
        fraction("events.hot_pixel_fraction", self.hot_pixel_fraction)


SENSOR_PRESETS = {
    "realistic": EventConfig(),
    "clean": EventConfig(
        threshold_sigma=0.0,
        refractory_us=0.0,
        photoreceptor_cutoff_hz=0.0,
        leak_rate_hz=0.0,
        shot_noise_rate_hz=0.0,
        hot_pixel_fraction=0.0,
        timestamp_jitter_us=0.0,
    ),
}


def sensor_preset(name: str) -> EventConfig:
    """The sensor preset ``name``: ``realistic`` (the default) or ``clean`` (ideal pixels)."""
    if name not in SENSOR_PRESETS:
        raise SynthConfigError(
            f"unknown sensor preset {quoted(name)}; known presets: {', '.join(SENSOR_PRESETS)}"
        )
    return SENSOR_PRESETS[name]


@dataclass(frozen=True)
class DatasetConfig:
    """How many sequences of how many ground-truth maps (10 Hz, as DSEC).

    Attributes:
        num_train_sequences, num_test_sequences: sequences in ``train/`` and ``test/`` (shared among
            the families by :class:`FamilyWeights`).
        frames_per_sequence: disparity maps per sequence; the sequence lasts ``(frames - 1) / 10`` s.
        test_csv_stride: the test ``<seq>.csv`` lists every ``stride``-th map after the first
            (1: all of them; 10: 1 Hz, as DSEC's test set).
    """

    num_train_sequences: int = 24
    num_test_sequences: int = 8
    frames_per_sequence: int = 21
    test_csv_stride: int = 1

    def __post_init__(self):
        check_finite(self, "dataset.")
        non_negative("dataset.num_train_sequences", self.num_train_sequences)
        non_negative("dataset.num_test_sequences", self.num_test_sequences)
        for name in ("num_train_sequences", "num_test_sequences"):
            if getattr(self, name) > MAX_SYNTHETIC_SEQUENCES:
                fail(f"dataset.{name}", getattr(self, name), f"<= {MAX_SYNTHETIC_SEQUENCES:,}")
        if self.num_train_sequences + self.num_test_sequences < 1:
            fail(
                "dataset.num_train_sequences + dataset.num_test_sequences",
                self.num_train_sequences + self.num_test_sequences,
                ">= 1",
            )
        if not 2 <= self.frames_per_sequence <= MAX_FRAMES_PER_SEQUENCE:
            fail(
                "dataset.frames_per_sequence",
                self.frames_per_sequence,
                f">= 2 and <= {MAX_FRAMES_PER_SEQUENCE}",
            )
        if self.test_csv_stride < 1:
            fail("dataset.test_csv_stride", self.test_csv_stride, ">= 1")
