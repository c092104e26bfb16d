"""Every parameter of the synthetic generator, as typed dataclasses (saved whole in ``meta.yaml``).

Units are in the field names: ``_px`` pixels, ``_m`` metres, ``_s`` seconds, ``_us`` microseconds,
``_hz`` per second (per pixel for noise rates), ``_deg`` degrees, ``_dps`` degrees per second,
``_mps`` metres per second. A ``(low, high)`` pair is the range a value is drawn from, uniformly
unless its docstring says otherwise. Log intensity is natural log. The source of each default is
in its docstring or in ``docs/synthetic.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass

from evstereo.disparity_io import MAX_DISPARITY_PNG
from evstereo.limits import MAX_FRAMES_PER_SEQUENCE, MAX_IMAGE_SIDE

FAMILIES = ("planes", "flying", "driving", "indoor")
TEXTURE_MODELS = ("pattern", "dead_leaves", "power_law", "photo")
# The ground truth PNG stores round(256 d), 0 meaning invalid: the smallest disparity it keeps.
MIN_STORABLE_DISPARITY_PX = 1.0 / 256


class SynthConfigError(ValueError):
    """A generation parameter with an impossible value; the message names the parameter."""


@dataclass
class RigConfig:
    """A rectified stereo pair of event cameras: identical pinhole cameras, right one ``baseline_m`` to the right.

    The principal point is the image centre, ``((width - 1) / 2, (height - 1) / 2)``. The ``indoor``
    family replaces the baseline by its own (a hand-held rig).
    """

    height: int = 144
    width: int = 192
    focal_px: float = 175.0
    baseline_m: float = 0.6


@dataclass
class FamilyWeights:
    """How the sequences of each split are shared among the scene families (weights, any positive sum).

    Each split gives every family ``round(n * weight / total)`` sequences (largest remainders first,
    ties to the family listed first); a family of weight 0 has none.
    """

    planes: float = 1.0
    flying: float = 1.0
    driving: float = 1.0
    indoor: float = 1.0

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in FAMILIES}

    @classmethod
    def only(cls, *names: str) -> FamilyWeights:
        """Weight 1 for the families named, 0 for the others."""
        for name in names:
            if name not in FAMILIES:
                raise SynthConfigError(
                    f"unknown scene family {name!r}; known families: {', '.join(FAMILIES)}"
                )
        return cls(**{name: float(name in names) for name in FAMILIES})


@dataclass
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


@dataclass
class PlanesConfig:
    """The ``planes`` family: a textured background plane and textured planar objects in front of it.

    Attributes:
        disparity_range_px: every surface point in view keeps its disparity inside this range for the
            whole sequence (placements that leave it are drawn again).
        background_disparity_px: disparity of the background where the optical axis meets it.
        background_max_slant_deg: largest angle between the background's normal and the optical axis.
        num_objects: inclusive range of the number of objects per sequence.
        object_radius_fraction: object radius in pixels, as a fraction of the image height.
        object_disparity_px: disparity of an object's centre (uniform in disparity, not depth).
        slanted_object_fraction: probability that an object is slanted.
        object_max_slant_deg: largest slant of a slanted object.
        polygon_fraction: probability that an outline is a polygon with 3-8 straight edges; otherwise
            it is a smooth random blob.
    """

    disparity_range_px: tuple[float, float] = (2.0, 40.0)
    background_disparity_px: tuple[float, float] = (2.5, 6.0)
    background_max_slant_deg: float = 35.0
    num_objects: tuple[int, int] = (5, 10)
    object_radius_fraction: tuple[float, float] = (0.15, 0.5)
    object_disparity_px: tuple[float, float] = (5.0, 40.0)
    slanted_object_fraction: float = 0.5
    object_max_slant_deg: float = 60.0
    polygon_fraction: float = 0.5


@dataclass
class FlyingConfig:
    """The ``flying`` family: objects of every shape at random depths, each with its own 6-DoF motion,
    in front of a textured background (as FlyingThings3D, Mayer et al., CVPR 2016).

    Attributes:
        num_objects: inclusive range of the number of objects.
        background_disparity_px: disparity of the background on the optical axis (log-uniform: many
            far backgrounds, down to a fraction of a pixel).
        background_max_slant_deg: largest slant of the background.
        object_disparity_px: disparity of an object's centre (uniform), at most ``max_disparity_px``.
        object_size_fraction: object radius in pixels as a fraction of the image height (log-uniform).
        thin_fraction: probability that an object is a thin rod or wire.
        thin_width_px: apparent width of a thin rod where it is placed (log-uniform).
        object_speed_px_s: largest image speed of an object along each image axis.
        object_depth_speed_fraction: largest speed along the optical axis, as a fraction of the
            object's depth per second.
        object_angular_speed_dps: largest angular speed of an object about each of its axes.
    """

    num_objects: tuple[int, int] = (10, 40)
    background_disparity_px: tuple[float, float] = (0.1, 5.0)
    background_max_slant_deg: float = 30.0
    object_disparity_px: tuple[float, float] = (2.0, 40.0)
    object_size_fraction: tuple[float, float] = (0.05, 0.3)
    thin_fraction: float = 0.15
    thin_width_px: tuple[float, float] = (1.0, 3.0)
    object_speed_px_s: tuple[float, float] = (15.0, 100.0)
    object_depth_speed_fraction: float = 0.2
    object_angular_speed_dps: float = 90.0


@dataclass
class DrivingConfig:
    """The ``driving`` family: a street as DSEC's car sees it (Gehrig et al., RA-L 2021).

    A straight road with lane markings between sidewalks, building facades (boxes), poles and
    signs, parked and moving cars (boxes), trees and bushes (textured ellipsoids on trunks), fences
    and railings (lattices), terrain beyond the sidewalks (height fields), and the sky (a far plane).
    The rig drives forward at a speed drawn from ``speed_mps`` with yaw and pitch wobble.

    Attributes:
        speed_mps: forward speed of the rig (log-uniform: city traffic is slow more often than fast).
        yaw_wobble_dps, pitch_wobble_dps, roll_wobble_dps: largest angular speed of the wobble.
        wobble_period_s: periods of the wobble (sinusoids).
        camera_height_m: height of the cameras above the road.
        camera_pitch_deg: pitch of the optical axis (negative: looking down).
        lane_width_m, num_lanes: the road.
        sidewalk_width_m: sidewalks on both sides.
        building_height_m: facades (boxes) along both sides, with gaps between them.
        building_gap_fraction: probability of a gap instead of a building.
        pole_spacing_m: distance between poles along each side.
        parked_car_fraction: probability that a parking slot (every 6 m) holds a car.
        moving_cars: inclusive range of the number of cars driving on the road.
        tree_spacing_m: distance between trees along each side.
        fence_fraction: probability that a stretch of sidewalk has a fence or railing.
        sky_distance_m: distance of the sky plane (disparity f b / distance: a fraction of a pixel).
        view_distance_m: how far ahead of the rig's last position the street is built.
        hood_fraction: fraction of the image height, at the bottom, that the car's own hood covers
            (it moves with the cameras; its pixels have no ground truth, as a lidar-based ground
            truth has none on the car itself). 0: no hood.
    """

    speed_mps: tuple[float, float] = (3.0, 15.0)
    yaw_wobble_dps: float = 4.0
    pitch_wobble_dps: float = 1.5
    roll_wobble_dps: float = 0.5
    wobble_period_s: tuple[float, float] = (0.4, 2.5)
    camera_height_m: tuple[float, float] = (1.2, 1.6)
    camera_pitch_deg: tuple[float, float] = (-2.5, 1.0)
    lane_width_m: float = 3.5
    num_lanes: tuple[int, int] = (2, 4)
    sidewalk_width_m: tuple[float, float] = (1.5, 4.0)
    building_height_m: tuple[float, float] = (5.0, 25.0)
    building_gap_fraction: float = 0.25
    pole_spacing_m: tuple[float, float] = (10.0, 30.0)
    parked_car_fraction: float = 0.4
    moving_cars: tuple[int, int] = (0, 4)
    tree_spacing_m: tuple[float, float] = (8.0, 25.0)
    fence_fraction: float = 0.3
    sky_distance_m: tuple[float, float] = (300.0, 3000.0)
    view_distance_m: float = 150.0
    hood_fraction: float = 0.15


@dataclass
class IndoorConfig:
    """The ``indoor`` family: a room, a table with clutter, a hand-held rig.

    Attributes:
        baseline_m: the rig's baseline in this family (a hand-held pair: MVSEC's stereo DAVIS rig
            has about 10 cm; Zhu et al., RA-L 2018), replacing ``rig.baseline_m``.
        room_width_m, room_depth_m, room_height_m: the room (walls, floor, ceiling: a box seen from inside).
        clutter_distance_m: distance from the camera of the clutter (objects on and around the table).
        num_clutter: inclusive range of the number of clutter objects.
        speed_mps: largest speed of the hand-held rig along each axis.
        angular_speed_dps: largest angular speed about its x (pitch), y (yaw), z (roll) axes.
        motion_period_s: periods of the hand's motion (sinusoids).
    """

    baseline_m: float = 0.1
    room_width_m: tuple[float, float] = (3.5, 7.0)
    room_depth_m: tuple[float, float] = (4.0, 8.0)
    room_height_m: tuple[float, float] = (2.4, 3.2)
    clutter_distance_m: tuple[float, float] = (0.5, 4.0)
    num_clutter: tuple[int, int] = (8, 25)
    speed_mps: tuple[float, float, float] = (0.3, 0.2, 0.2)
    angular_speed_dps: tuple[float, float, float] = (15.0, 25.0, 8.0)
    motion_period_s: tuple[float, float] = (0.3, 2.0)


@dataclass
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


@dataclass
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
    """A fresh copy of the sensor preset ``name``: ``realistic`` (the default) or ``clean`` (ideal pixels)."""
    if name not in SENSOR_PRESETS:
        raise SynthConfigError(f"unknown sensor preset {name!r}; known presets: {', '.join(SENSOR_PRESETS)}")
    return EventConfig(**{f.name: getattr(SENSOR_PRESETS[name], f.name) for f in fields(EventConfig)})


@dataclass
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


@dataclass
class SynthConfig:
    """The whole generator configuration; ``name`` is the preset it came from (or ``custom``).

    ``max_disparity_px`` bounds the disparity of every visible point of the ``flying``, ``driving``
    and ``indoor`` families (``planes`` has its own range).
    """

    name: str = "custom"
    rig: RigConfig = field(default_factory=RigConfig)
    families: FamilyWeights = field(default_factory=FamilyWeights)
    max_disparity_px: float = 40.0
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    planes: PlanesConfig = field(default_factory=PlanesConfig)
    flying: FlyingConfig = field(default_factory=FlyingConfig)
    driving: DrivingConfig = field(default_factory=DrivingConfig)
    indoor: IndoorConfig = field(default_factory=IndoorConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    events: EventConfig = field(default_factory=EventConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)

    def validate(self) -> SynthConfig:
        """Return ``self`` when every value is possible; raise :class:`SynthConfigError` naming the first bad one."""
        _check_finite(self, "")
        _validate_rig(self.rig)
        _validate_families(self.families)
        if not 0 < self.max_disparity_px < min(self.rig.width, MAX_DISPARITY_PNG):
            _fail(
                "max_disparity_px",
                self.max_disparity_px,
                f"in (0, min(rig.width, {MAX_DISPARITY_PNG:.1f}))",
            )
        _validate_appearance(self.appearance)
        _validate_planes(self.planes, self.rig)
        _validate_flying(self.flying, self.max_disparity_px)
        _validate_driving(self.driving, self.rig)
        _validate_indoor(self.indoor)
        _validate_motion(self.motion)
        _validate_events(self.events)
        _validate_dataset(self.dataset)
        return self


def _fail(name: str, value, requirement: str) -> None:
    raise SynthConfigError(f"{name} must be {requirement}, got {value!r}")


def _check_finite(config, prefix: str) -> None:
    for f in fields(config):
        value = getattr(config, f.name)
        name = f"{prefix}{f.name}"
        if is_dataclass(value):
            _check_finite(value, f"{name}.")
            continue
        items = value if isinstance(value, (tuple, list)) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in items):
            _fail(name, value, "finite")


def _positive(name: str, value) -> None:
    if not value > 0:
        _fail(name, value, "> 0")


def _non_negative(name: str, value) -> None:
    if not value >= 0:
        _fail(name, value, ">= 0")


def _fraction(name: str, value) -> None:
    if not 0 <= value <= 1:
        _fail(name, value, "in [0, 1]")


def _range(name: str, value, low_bound=None) -> None:
    low, high = value
    if not low <= high:
        _fail(name, value, "a (low, high) pair with low <= high")
    if low_bound is not None and not low > low_bound:
        _fail(name, value, f"a range above {low_bound}")


def _count_range(name: str, value) -> None:
    _range(name, value)
    _non_negative(name, value[0])


def _validate_rig(rig: RigConfig) -> None:
    if not (16 <= rig.height <= MAX_IMAGE_SIDE and 16 <= rig.width <= MAX_IMAGE_SIDE):
        _fail(
            "rig.height/rig.width",
            (rig.height, rig.width),
            f"at least 16 pixels each and at most {MAX_IMAGE_SIDE}",
        )
    _positive("rig.focal_px", rig.focal_px)
    _positive("rig.baseline_m", rig.baseline_m)


def _validate_families(weights: FamilyWeights) -> None:
    for name, value in weights.as_dict().items():
        _non_negative(f"families.{name}", value)
    total = sum(weights.as_dict().values())
    if not total > 0:
        _fail("families", weights.as_dict(), "weights that sum to a positive number")


def _validate_appearance(appearance: AppearanceConfig) -> None:
    a = appearance
    _range("appearance.texture_scale_px", a.texture_scale_px, 0)
    if len(a.texture_models) != len(TEXTURE_MODELS) or any(w < 0 for w in a.texture_models):
        _fail(
            "appearance.texture_models",
            a.texture_models,
            f"{len(TEXTURE_MODELS)} weights >= 0 {TEXTURE_MODELS}",
        )
    if not sum(a.texture_models) > 0:
        _fail("appearance.texture_models", a.texture_models, "weights that sum to a positive number")
    _range("appearance.power_law_alpha", a.power_law_alpha, 0)
    for name in ("log_contrast", "weak_log_contrast", "mean_log_intensity", "dim_log_gain", "shading"):
        _range(f"appearance.{name}", getattr(a, name))
    _non_negative("appearance.log_contrast", a.log_contrast[0])
    _non_negative("appearance.weak_log_contrast", a.weak_log_contrast[0])
    _non_negative("appearance.shading", a.shading[0])
    if a.shading[1] > 1:
        _fail("appearance.shading", a.shading, "a range inside [0, 1]")
    for name in ("weak_texture_fraction", "dim_scene_fraction", "flicker_fraction", "exposure_step_fraction"):
        _fraction(f"appearance.{name}", getattr(a, name))
    if not 0 <= a.weak_region_fraction < 1:
        _fail("appearance.weak_region_fraction", a.weak_region_fraction, "in [0, 1)")
    _range("appearance.flicker_hz", a.flicker_hz, 0)
    _range("appearance.flicker_log_amplitude", a.flicker_log_amplitude)
    _non_negative("appearance.flicker_log_amplitude", a.flicker_log_amplitude[0])
    _range("appearance.exposure_log_step", a.exposure_log_step)
    _non_negative("appearance.exposure_log_step", a.exposure_log_step[0])
    _range("appearance.exposure_ramp_s", a.exposure_ramp_s, 0)
    _non_negative("appearance.optical_blur_sigma_px", a.optical_blur_sigma_px)


def _validate_planes(planes: PlanesConfig, rig: RigConfig) -> None:
    _range("planes.disparity_range_px", planes.disparity_range_px, 0)
    d_min, d_max = planes.disparity_range_px
    if d_max >= min(rig.width, MAX_DISPARITY_PNG):
        _fail(
            "planes.disparity_range_px",
            planes.disparity_range_px,
            f"below the image width ({rig.width}) and the PNG limit ({MAX_DISPARITY_PNG:.1f})",
        )
    for name in ("background_disparity_px", "object_disparity_px"):
        value = getattr(planes, name)
        _range(f"planes.{name}", value, 0)
        if value[0] < d_min or value[1] > d_max:
            _fail(f"planes.{name}", value, f"inside planes.disparity_range_px {planes.disparity_range_px}")
    if not 0 <= planes.background_max_slant_deg < 60:
        _fail("planes.background_max_slant_deg", planes.background_max_slant_deg, "in [0, 60)")
    if not 0 <= planes.object_max_slant_deg < 80:
        _fail("planes.object_max_slant_deg", planes.object_max_slant_deg, "in [0, 80)")
    _count_range("planes.num_objects", planes.num_objects)
    _range("planes.object_radius_fraction", planes.object_radius_fraction, 0)
    for name in ("slanted_object_fraction", "polygon_fraction"):
        _fraction(f"planes.{name}", getattr(planes, name))


def _validate_flying(flying: FlyingConfig, max_disparity: float) -> None:
    _count_range("flying.num_objects", flying.num_objects)
    _range("flying.background_disparity_px", flying.background_disparity_px, MIN_STORABLE_DISPARITY_PX)
    _range("flying.object_disparity_px", flying.object_disparity_px, 0)
    if flying.object_disparity_px[1] > max_disparity or flying.background_disparity_px[1] > max_disparity:
        _fail(
            "flying.object_disparity_px",
            flying.object_disparity_px,
            f"at most max_disparity_px ({max_disparity})",
        )
    if not 0 <= flying.background_max_slant_deg < 60:
        _fail("flying.background_max_slant_deg", flying.background_max_slant_deg, "in [0, 60)")
    _range("flying.object_size_fraction", flying.object_size_fraction, 0)
    _fraction("flying.thin_fraction", flying.thin_fraction)
    _range("flying.thin_width_px", flying.thin_width_px, 0)
    _range("flying.object_speed_px_s", flying.object_speed_px_s)
    _non_negative("flying.object_speed_px_s", flying.object_speed_px_s[0])
    if not 0 <= flying.object_depth_speed_fraction < 1:
        _fail("flying.object_depth_speed_fraction", flying.object_depth_speed_fraction, "in [0, 1)")
    _non_negative("flying.object_angular_speed_dps", flying.object_angular_speed_dps)


def _validate_driving(driving: DrivingConfig, rig: RigConfig) -> None:
    d = driving
    _range("driving.speed_mps", d.speed_mps)
    _non_negative("driving.speed_mps", d.speed_mps[0])
    for name in ("yaw_wobble_dps", "pitch_wobble_dps", "roll_wobble_dps"):
        _non_negative(f"driving.{name}", getattr(d, name))
    for name in ("wobble_period_s", "camera_height_m", "sidewalk_width_m", "building_height_m"):
        _range(f"driving.{name}", getattr(d, name), 0)
    _range("driving.pole_spacing_m", d.pole_spacing_m, 0)
    _range("driving.tree_spacing_m", d.tree_spacing_m, 0)
    _range("driving.camera_pitch_deg", d.camera_pitch_deg)
    if not (-30 < d.camera_pitch_deg[0] and d.camera_pitch_deg[1] < 30):
        _fail("driving.camera_pitch_deg", d.camera_pitch_deg, "inside (-30, 30)")
    _positive("driving.lane_width_m", d.lane_width_m)
    _range("driving.num_lanes", d.num_lanes)
    _positive("driving.num_lanes", d.num_lanes[0])
    _count_range("driving.moving_cars", d.moving_cars)
    for name in ("building_gap_fraction", "parked_car_fraction", "fence_fraction"):
        _fraction(f"driving.{name}", getattr(d, name))
    if not 0 <= d.hood_fraction <= 0.4:
        _fail("driving.hood_fraction", d.hood_fraction, "in [0, 0.4]")
    _range("driving.sky_distance_m", d.sky_distance_m, 0)
    far_disparity = rig.focal_px * rig.baseline_m / d.sky_distance_m[1]
    if far_disparity < 2 * MIN_STORABLE_DISPARITY_PX:
        _fail(
            "driving.sky_distance_m",
            d.sky_distance_m,
            f"near enough that the sky's disparity f b / distance ({far_disparity:.4f} px) stays "
            f">= {2 * MIN_STORABLE_DISPARITY_PX:.4f} px (the PNG stores round(256 d), 0 = invalid)",
        )
    _positive("driving.view_distance_m", d.view_distance_m)


def _validate_indoor(indoor: IndoorConfig) -> None:
    _positive("indoor.baseline_m", indoor.baseline_m)
    for name in ("room_width_m", "room_depth_m", "room_height_m", "clutter_distance_m", "motion_period_s"):
        _range(f"indoor.{name}", getattr(indoor, name), 0)
    if indoor.room_height_m[0] < 2.0 or indoor.room_width_m[0] < 2.0 or indoor.room_depth_m[0] < 2.5:
        _fail("indoor.room_*_m", (indoor.room_width_m, indoor.room_depth_m, indoor.room_height_m),
              "rooms of at least 2 m wide, 2.5 m deep, 2 m high")  # fmt: skip
    _count_range("indoor.num_clutter", indoor.num_clutter)
    for name in ("speed_mps", "angular_speed_dps"):
        for value in getattr(indoor, name):
            _non_negative(f"indoor.{name}", value)


def _validate_motion(motion: MotionConfig) -> None:
    for name in ("ego_speed_mps", "ego_angular_speed_dps"):
        for value in getattr(motion, name):
            _non_negative(f"motion.{name}", value)
    _range("motion.motion_period_s", motion.motion_period_s, 0)
    _fraction("motion.moving_object_fraction", motion.moving_object_fraction)
    _range("motion.object_speed_px_s", motion.object_speed_px_s)
    _non_negative("motion.object_speed_px_s", motion.object_speed_px_s[0])
    if not 0 < motion.max_subframe_shift_px <= 2:
        _fail("motion.max_subframe_shift_px", motion.max_subframe_shift_px, "in (0, 2]")
    if not 0 < motion.max_subframe_log_change <= 0.5:
        _fail("motion.max_subframe_log_change", motion.max_subframe_log_change, "in (0, 0.5]")
    if not 1 <= motion.max_subframe_interval_us <= 100_000:
        _fail("motion.max_subframe_interval_us", motion.max_subframe_interval_us, "in [1, 100000]")


def _validate_events(events: EventConfig) -> None:
    _positive("events.threshold_min", events.threshold_min)
    for name in ("threshold_on", "threshold_off"):
        value = getattr(events, name)
        _positive(f"events.{name}", value)
        if not value >= events.threshold_min:
            _fail(f"events.{name}", value, f">= events.threshold_min ({events.threshold_min})")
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
        _non_negative(f"events.{name}", getattr(events, name))
    if not 0 <= events.leak_rate_spread < 1:
        _fail("events.leak_rate_spread", events.leak_rate_spread, "in [0, 1)")
    if not 0 < events.shot_noise_bright_factor <= 1:
        _fail("events.shot_noise_bright_factor", events.shot_noise_bright_factor, "in (0, 1]")
    _fraction("events.noise_on_fraction", events.noise_on_fraction)
    _fraction("events.hot_pixel_fraction", events.hot_pixel_fraction)


def _validate_dataset(dataset: DatasetConfig) -> None:
    _non_negative("dataset.num_train_sequences", dataset.num_train_sequences)
    _non_negative("dataset.num_test_sequences", dataset.num_test_sequences)
    if dataset.num_train_sequences + dataset.num_test_sequences < 1:
        _fail(
            "dataset.num_train_sequences + dataset.num_test_sequences",
            dataset.num_train_sequences + dataset.num_test_sequences,
            ">= 1",
        )
    if not 2 <= dataset.frames_per_sequence <= MAX_FRAMES_PER_SEQUENCE:
        _fail(
            "dataset.frames_per_sequence",
            dataset.frames_per_sequence,
            f">= 2 and <= {MAX_FRAMES_PER_SEQUENCE}",
        )
    if dataset.test_csv_stride < 1:
        _fail("dataset.test_csv_stride", dataset.test_csv_stride, ">= 1")
