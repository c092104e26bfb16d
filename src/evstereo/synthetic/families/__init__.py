"""Scene families: each draws a random scene (primitives, rig trajectory, light) for one sequence.

=========  ==================================================================================
family     what (module)
=========  ==================================================================================
planes     textured planar cut-outs in front of a textured plane (:mod:`.planes`, the first world)
flying     objects of every shape, each moving on its own, before a far background (:mod:`.flying`)
driving    a street seen from a car with DSEC's rig (:mod:`.driving`)
indoor     a room, a table with clutter, a hand-held rig (:mod:`.indoor`)
=========  ==================================================================================

A family is one module (its configuration section, its checks and its sampler, see
:mod:`.family`) and one line of :data:`REGISTRY`.
"""

from __future__ import annotations

import numpy as np

from evstereo.config import quoted
from evstereo.synthetic.checks import SynthConfigError
from evstereo.synthetic.families import driving, flying, indoor, planes
from evstereo.synthetic.families.family import SceneFamily, WholeConfig
from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Scene, SceneError

#: Every scene family, in the order the sequences of a split are numbered and seeded.
REGISTRY: dict[str, SceneFamily] = {
    family.name: family
    for family in (
        planes.FAMILY,
        flying.FAMILY,
        driving.FAMILY,
        indoor.FAMILY,
    )
}
FAMILIES = tuple(REGISTRY)
SCENE_ATTEMPTS = 10


def scene_family(name: str) -> SceneFamily:
    """The registered family ``name``; raises :class:`SynthConfigError` for an unknown one."""
    if name not in REGISTRY:
        raise SynthConfigError(f"unknown scene family {quoted(name)}; known families: {', '.join(FAMILIES)}")
    return REGISTRY[name]


def family_rig(config: WholeConfig, family: str) -> StereoRig:
    """The rig ``family`` films with: ``config.rig``, or the family's own (``indoor``: hand-held)."""
    return scene_family(family).rig(StereoRig.from_config(config.rig), config)


def sample_family(
    family: str, rng: np.random.Generator, rig: StereoRig, config: WholeConfig, duration_s: float
) -> Scene:
    """A random scene of ``family`` (one of :data:`FAMILIES`).

    A draw that cannot be made to fit (a backdrop nearer than the disparity limit, say) is drawn
    again from the same generator, up to :data:`SCENE_ATTEMPTS` times; then its SceneError is raised.
    """
    sample = scene_family(family).sample
    for attempt in range(SCENE_ATTEMPTS):
        try:
            return sample(rng, rig, config, duration_s)
        except SceneError:
            if attempt == SCENE_ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable")
