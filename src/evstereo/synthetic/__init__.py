"""Synthetic stereo event data with exact ground-truth disparity, written in the DSEC layout.

Quick start::

    from evstereo.synthetic import generate
    root = generate("demo", "data/synthetic_demo", seed=0, preview=True)

or ``evstereo synth --preset demo --out data/synthetic_demo --preview``. Four scene families
(``planes``, ``flying``, ``driving``, ``indoor``) mixed by weight, primitives ray-cast exactly,
natural textures, a realistic event sensor: the world and every parameter are described in
``docs/synthetic.md``.
"""

from evstereo.synthetic.config import (
    FAMILIES,
    SENSOR_PRESETS,
    AppearanceConfig,
    DatasetConfig,
    DrivingConfig,
    EventConfig,
    FamilyWeights,
    FlyingConfig,
    IndoorConfig,
    MotionConfig,
    PlanesConfig,
    RigConfig,
    SynthConfig,
    SynthConfigError,
    sensor_preset,
)
from evstereo.synthetic.event_simulator import EventSimulator
from evstereo.synthetic.families import family_rig, sample_family
from evstereo.synthetic.generator import (
    META_FILE,
    SequenceJob,
    SyntheticMeta,
    generate,
    read_meta,
    resolve_config,
    sequence_jobs,
    simulate_job,
)
from evstereo.synthetic.motion import RigTrajectory, SmoothPath
from evstereo.synthetic.presets import PRESET_NAMES, get_preset
from evstereo.synthetic.preview import write_preview
from evstereo.synthetic.primitives import (
    Box,
    Cylinder,
    Ellipsoid,
    HeightField,
    Lattice,
    PlanarSurface,
    PrimitiveError,
    RigidMotion,
)
from evstereo.synthetic.renderer import View, max_displacement, render_view
from evstereo.synthetic.rig import StereoRig, cam_to_cam_yaml
from evstereo.synthetic.scene import ExposureStep, Lighting, Scene, SceneError
from evstereo.synthetic.sequence import SequenceData, ground_truth_disparity, simulate_sequence
from evstereo.synthetic.textures import PATTERNS, TextureBank, make_texture
from evstereo.synthetic.writer import write_sequence

__all__ = [
    "FAMILIES",
    "META_FILE",
    "PATTERNS",
    "PRESET_NAMES",
    "SENSOR_PRESETS",
    "AppearanceConfig",
    "Box",
    "Cylinder",
    "DatasetConfig",
    "DrivingConfig",
    "Ellipsoid",
    "EventConfig",
    "EventSimulator",
    "ExposureStep",
    "FamilyWeights",
    "FlyingConfig",
    "HeightField",
    "IndoorConfig",
    "Lattice",
    "Lighting",
    "MotionConfig",
    "PlanarSurface",
    "PlanesConfig",
    "PrimitiveError",
    "RigConfig",
    "RigTrajectory",
    "RigidMotion",
    "Scene",
    "SceneError",
    "SequenceData",
    "SequenceJob",
    "SmoothPath",
    "StereoRig",
    "SynthConfig",
    "SynthConfigError",
    "SyntheticMeta",
    "TextureBank",
    "View",
    "cam_to_cam_yaml",
    "family_rig",
    "generate",
    "get_preset",
    "ground_truth_disparity",
    "make_texture",
    "max_displacement",
    "read_meta",
    "render_view",
    "resolve_config",
    "sample_family",
    "sensor_preset",
    "sequence_jobs",
    "simulate_job",
    "simulate_sequence",
    "write_preview",
    "write_sequence",
]
