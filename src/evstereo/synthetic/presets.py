"""Named configurations: ``tiny`` (unit tests), ``demo`` (the CPU demo), ``dsec`` (DSEC-sized benchmarks).

``dsec`` copies DSEC's rectified event cameras (480x640, f = 583.3 px, b = 0.6 m, so f b = 350 px m;
the ``cam_to_cam.yaml`` of a DSEC sequence's calibration) and disparities up to 100 px. ``demo`` and
``tiny`` scale the image down (f with the width, b kept), and with it every pixel quantity
(disparities, texture scales, object speeds); distances in metres stay. ``demo`` and ``dsec`` mix
the four scene families equally with the ``realistic`` sensor; ``tiny`` has two ``planes`` and one
``indoor`` training sequence and one test sequence of each, so that a held-out family can be tried
in seconds.
"""

from __future__ import annotations

from evstereo.config import quoted
from evstereo.data.layout import SENSOR_SIZE
from evstereo.synthetic.config import (
    AppearanceConfig,
    DatasetConfig,
    FamilyWeights,
    FlyingConfig,
    MotionConfig,
    PlanesConfig,
    RigConfig,
    SynthConfig,
    SynthConfigError,
    sensor_preset,
)

DSEC_FOCAL_PX = 583.3
DSEC_BASELINE_M = 0.6
DSEC_HEIGHT, DSEC_WIDTH = SENSOR_SIZE


def _rig(width: int, height: int) -> RigConfig:
    return RigConfig(
        height=height, width=width, focal_px=DSEC_FOCAL_PX * width / DSEC_WIDTH, baseline_m=DSEC_BASELINE_M
    )


_PRESETS = {
    "tiny": SynthConfig(
        name="tiny",
        rig=_rig(64, 48),
        families=FamilyWeights(planes=2.0, flying=0.0, driving=0.0, indoor=1.0),
        max_disparity_px=12.0,
        appearance=AppearanceConfig(texture_scale_px=(1.5, 5.0)),
        planes=PlanesConfig(
            disparity_range_px=(1.0, 12.0),
            background_disparity_px=(1.2, 2.5),
            num_objects=(2, 4),
            object_disparity_px=(2.0, 12.0),
        ),
        flying=FlyingConfig(
            num_objects=(4, 10),
            background_disparity_px=(0.05, 2.0),
            object_disparity_px=(1.0, 12.0),
            object_speed_px_s=(5.0, 33.0),
        ),
        motion=MotionConfig(object_speed_px_s=(5.0, 27.0)),
        events=sensor_preset("realistic"),
        dataset=DatasetConfig(num_train_sequences=3, num_test_sequences=2, frames_per_sequence=4),
    ),
    "demo": SynthConfig(
        name="demo",
        rig=_rig(192, 144),
        families=FamilyWeights(planes=1.0, flying=1.0, driving=1.0, indoor=1.0),
        max_disparity_px=40.0,
        events=sensor_preset("realistic"),
        dataset=DatasetConfig(num_train_sequences=24, num_test_sequences=8, frames_per_sequence=21),
    ),
    "dsec": SynthConfig(
        name="dsec",
        rig=_rig(DSEC_WIDTH, DSEC_HEIGHT),
        families=FamilyWeights(planes=1.0, flying=1.0, driving=1.0, indoor=1.0),
        max_disparity_px=100.0,
        appearance=AppearanceConfig(texture_scale_px=(3.0, 30.0), optical_blur_sigma_px=0.8),
        planes=PlanesConfig(
            disparity_range_px=(4.0, 100.0),
            background_disparity_px=(5.0, 15.0),
            object_disparity_px=(12.0, 100.0),
        ),
        flying=FlyingConfig(
            background_disparity_px=(0.3, 15.0),
            object_disparity_px=(6.0, 100.0),
            object_speed_px_s=(50.0, 333.0),
        ),
        motion=MotionConfig(object_speed_px_s=(50.0, 267.0)),
        events=sensor_preset("realistic"),
        dataset=DatasetConfig(
            num_train_sequences=4, num_test_sequences=4, frames_per_sequence=11, test_csv_stride=10
        ),
    ),
}

PRESET_NAMES = tuple(_PRESETS)


def get_preset(name: str) -> SynthConfig:
    """The preset ``name`` (one of :data:`PRESET_NAMES`); frozen, so change it with :func:`dataclasses.replace`
    or :func:`~evstereo.config.apply_overrides`."""
    if name not in _PRESETS:
        raise SynthConfigError(
            f"unknown synthetic preset {quoted(name)}; known presets: {', '.join(PRESET_NAMES)}"
        )
    return _PRESETS[name]
