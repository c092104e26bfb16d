"""Synthetic stereo event data with exact ground-truth disparity, written in the DSEC layout.

Quick start::

    from evstereo.synthetic import generate
    root = generate("demo", "data/synthetic_demo", seed=0, preview=True)

or ``evstereo synth --preset demo --out data/synthetic_demo --preview``. The model and every
parameter are described in ``docs/synthetic.md``.
"""

from evstereo.synthetic.config import (
    DatasetConfig,
    EventConfig,
    MotionConfig,
    RigConfig,
    SceneConfig,
    SynthConfig,
    SynthConfigError,
)
from evstereo.synthetic.event_simulator import EventSimulator
from evstereo.synthetic.families.planes import sample_scene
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
from evstereo.synthetic.scene import Scene, SceneError
from evstereo.synthetic.sequence import SequenceData, ground_truth_disparity, simulate_sequence
from evstereo.synthetic.textures import PATTERNS, make_texture
from evstereo.synthetic.writer import write_sequence

__all__ = [
    "META_FILE",
    "PATTERNS",
    "PRESET_NAMES",
    "Box",
    "Cylinder",
    "DatasetConfig",
    "Ellipsoid",
    "EventConfig",
    "EventSimulator",
    "HeightField",
    "Lattice",
    "MotionConfig",
    "PlanarSurface",
    "PrimitiveError",
    "RigidMotion",
    "RigConfig",
    "RigTrajectory",
    "Scene",
    "SceneConfig",
    "SceneError",
    "SequenceData",
    "SequenceJob",
    "SmoothPath",
    "StereoRig",
    "SynthConfig",
    "SynthConfigError",
    "SyntheticMeta",
    "View",
    "cam_to_cam_yaml",
    "generate",
    "get_preset",
    "ground_truth_disparity",
    "make_texture",
    "max_displacement",
    "read_meta",
    "render_view",
    "resolve_config",
    "sample_scene",
    "sequence_jobs",
    "simulate_job",
    "simulate_sequence",
    "write_preview",
    "write_sequence",
]
