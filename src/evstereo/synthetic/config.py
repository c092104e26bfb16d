"""Every parameter of the synthetic generator, as frozen dataclasses (saved whole in ``meta.yaml``).

:class:`SynthConfig` holds the shared sections (:mod:`evstereo.synthetic.sections`: the rig, the
appearance, the motion, the event sensor, the data set's size), the weights of the scene families
(:class:`FamilyWeights`) and one section per registered family (its module in
:mod:`evstereo.synthetic.families` defines it). Both classes are built from the family registry,
so a new family adds its section and its weight without an edit here. Every section checks its
values when it is built, and :class:`SynthConfig` checks the sections against each other (the
disparity limits against the image width and the ground-truth PNG); a bad value raises
:class:`~evstereo.synthetic.checks.SynthConfigError` (a :class:`~evstereo.config.ConfigError`)
naming it.

>>> SynthConfig(max_disparity_px=300.0)
Traceback (most recent call last):
...
evstereo.synthetic.checks.SynthConfigError: max_disparity_px must be in (0, min(rig.width, 256.0)), got 300.0
"""

from __future__ import annotations

from dataclasses import field, make_dataclass

from evstereo.config import quoted
from evstereo.disparity_io import MAX_DISPARITY_PNG
from evstereo.synthetic.checks import (
    MIN_STORABLE_DISPARITY_PX,
    SynthConfigError,
    check_finite,
    fail,
    non_negative,
)
from evstereo.synthetic.families import FAMILIES, REGISTRY
from evstereo.synthetic.families.driving import DrivingConfig
from evstereo.synthetic.families.flying import FlyingConfig
from evstereo.synthetic.families.indoor import IndoorConfig
from evstereo.synthetic.families.planes import PlanesConfig
from evstereo.synthetic.sections import (
    SENSOR_PRESETS,
    TEXTURE_MODELS,
    AppearanceConfig,
    DatasetConfig,
    EventConfig,
    MotionConfig,
    RigConfig,
    sensor_preset,
)

__all__ = [
    "FAMILIES",
    "MIN_STORABLE_DISPARITY_PX",
    "SENSOR_PRESETS",
    "TEXTURE_MODELS",
    "AppearanceConfig",
    "DatasetConfig",
    "DrivingConfig",
    "EventConfig",
    "FamilyWeights",
    "FlyingConfig",
    "IndoorConfig",
    "MotionConfig",
    "PlanesConfig",
    "RigConfig",
    "SynthConfig",
    "SynthConfigError",
    "sensor_preset",
]


class _FamilyWeightsMethods:
    def __post_init__(self):
        check_finite(self, "families.")
        for name, value in self.as_dict().items():
            non_negative(f"families.{name}", value)
        if not sum(self.as_dict().values()) > 0:
            fail("families", self.as_dict(), "weights that sum to a positive number")

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in FAMILIES}

    @classmethod
    def only(cls, *names: str):
        """Weight 1 for the families named, 0 for the others."""
        for name in names:
            if name not in FAMILIES:
                raise SynthConfigError(
                    f"unknown scene family {quoted(name)}; known families: {', '.join(FAMILIES)}"
                )
        return cls(**{name: float(name in names) for name in FAMILIES})


FamilyWeights = make_dataclass(
    "FamilyWeights",
    [(name, float, 1.0) for name in FAMILIES],
    bases=(_FamilyWeightsMethods,),
    frozen=True,
    namespace={
        "__doc__": """How the sequences of each split are shared among the scene families (weights, any
    positive sum); one field per family of the registry, 1.0 each by default.

    Each split gives every family ``round(n * weight / total)`` sequences (largest remainders first,
    ties to the family listed first); a family of weight 0 has none.
    """
    },
)


FamilyWeights.__module__ = __name__  # make_dataclass names no module before Python 3.12 (pickling)


class _SynthConfigChecks:
    def __post_init__(self):
        check_finite(self, "")
        if not 0 < self.max_disparity_px < min(self.rig.width, MAX_DISPARITY_PNG):
            fail(
                "max_disparity_px", self.max_disparity_px, f"in (0, min(rig.width, {MAX_DISPARITY_PNG:.1f}))"
            )
        for family in REGISTRY.values():
            family.check(self)


SynthConfig = make_dataclass(
    "SynthConfig",
    [
        ("name", str, "custom"),
        ("rig", RigConfig, field(default_factory=RigConfig)),
        ("families", FamilyWeights, field(default_factory=FamilyWeights)),
        ("max_disparity_px", float, 40.0),
        ("appearance", AppearanceConfig, field(default_factory=AppearanceConfig)),
        *((f.name, f.config, field(default_factory=f.config)) for f in REGISTRY.values()),
        ("motion", MotionConfig, field(default_factory=MotionConfig)),
        ("events", EventConfig, field(default_factory=EventConfig)),
        ("dataset", DatasetConfig, field(default_factory=DatasetConfig)),
    ],
    bases=(_SynthConfigChecks,),
    frozen=True,
    namespace={
        "__doc__": """The whole generator configuration; ``name`` is the preset it came from (or ``custom``).

    Sections: ``rig``, ``families`` (weights), ``appearance``, one per scene family (``planes``,
    ``flying``, ``driving``, ``indoor``), ``motion``, ``events``, ``dataset``.
    ``max_disparity_px`` bounds the disparity of every visible point of the ``flying``, ``driving``
    and ``indoor`` families (``planes`` has its own range).
    """
    },
)
SynthConfig.__module__ = __name__
