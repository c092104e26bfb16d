"""What a scene family is to the generator: a name, its configuration section and its sampler.

A family module defines its section (a frozen dataclass checked in ``__post_init__``), a sampler
``sample(rng, rig, config, duration_s) -> Scene`` that reads ``config.<name>`` and the shared
sections of the whole :class:`~evstereo.synthetic.config.SynthConfig`, and ``FAMILY``, a
:class:`SceneFamily`; one line in :data:`evstereo.synthetic.families.REGISTRY` then adds it to the
configuration (a section ``<name>`` and a weight ``families.<name>``), to the generator and to the
split filters.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from evstereo.synthetic.rig import StereoRig
from evstereo.synthetic.scene import Scene

#: The whole configuration, :class:`evstereo.synthetic.config.SynthConfig`, as the families see it
#: (that class is built from the registry of families, so they cannot import it).
WholeConfig = Any


def no_cross_checks(config: WholeConfig) -> None:
    """For a family whose section needs no other section to be checked."""


def same_rig(rig: StereoRig, config: WholeConfig) -> StereoRig:
    """For a family that films with the configured rig."""
    return rig


@dataclass(frozen=True)
class SceneFamily:
    """A scene family.

    Attributes:
        name: the family's name: its section ``SynthConfig.<name>`` and its weight
            ``SynthConfig.families.<name>``, and the second word of its sequences' names.
        config: the frozen dataclass of its section (its defaults are the section's defaults).
        sample: ``(rng, rig, config, duration_s) -> Scene``, ``config`` the whole SynthConfig.
        check: ``(config) -> None``: checks of the section against the other sections (the rig,
            ``max_disparity_px``), raising :class:`~evstereo.synthetic.checks.SynthConfigError`.
        rig: ``(rig, config) -> StereoRig``: the rig this family films with.
    """

    name: str
    config: type
    sample: Callable[[np.random.Generator, StereoRig, WholeConfig, float], Scene]
    check: Callable[[WholeConfig], None] = no_cross_checks
    rig: Callable[[StereoRig, WholeConfig], StereoRig] = same_rig
