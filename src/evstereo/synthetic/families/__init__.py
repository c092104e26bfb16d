"""Scene families: each draws a random scene (primitives, rig trajectory, light) for one sequence.

=========  ==================================================================================
family     what (module)
=========  ==================================================================================
planes     textured planar cut-outs in front of a textured plane (:mod:`.planes`, the first world)
flying     objects of every shape, each moving on its own, before a far background (:mod:`.flying`)
driving    a street seen from a car with DSEC's rig (:mod:`.driving`)
indoor     a room, a table with clutter, a hand-held rig (:mod:`.indoor`)
=========  ==================================================================================
"""

from __future__ import annotations

import dataclasses

import numpy as np

from evstereo.synthetic.config import FAMILIES, SynthConfig, SynthConfigError
from evstereo.synthetic.families import driving, flying, indoor, planes
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Scene, SceneError

SCENE_ATTEMPTS = 10

SAMPLERS = {
    "planes": planes.sample,
    "flying": flying.sample,
    "driving": driving.sample,
    "indoor": indoor.sample,
}
assert tuple(SAMPLERS) == FAMILIES


def family_rig(config: SynthConfig, family: str) -> StereoRig:
    """The rig of ``family``: ``config.rig``, with ``indoor.baseline_m`` for the hand-held ``indoor`` rig."""
    rig = StereoRig.from_config(config.rig)
    if family == "indoor":
        rig = dataclasses.replace(rig, baseline_m=float(config.indoor.baseline_m))
    return rig


def sample_family(
    family: str, rng: np.random.Generator, rig: StereoRig, config: SynthConfig, duration_s: float
) -> Scene:
    """A random scene of ``family`` (one of :data:`~evstereo.synthetic.config.FAMILIES`).

    A draw that cannot be made to fit (a backdrop nearer than the disparity limit, say) is drawn
    again from the same generator, up to :data:`SCENE_ATTEMPTS` times; then its SceneError is raised.
    """
    if family not in SAMPLERS:
        raise SynthConfigError(f"unknown scene family {family!r}; known families: {', '.join(FAMILIES)}")
    for attempt in range(SCENE_ATTEMPTS):
        try:
            return SAMPLERS[family](rng, rig, config, duration_s)
        except SceneError:
            if attempt == SCENE_ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable")
