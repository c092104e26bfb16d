"""A scene: primitives (the first ones are backdrops), the rig's trajectory, and the light.

The light is a direction (a Lambertian term for the primitives that are shaded) and a global gain
that may change with time: flicker (a slow sinusoid of the log gain) and exposure steps (a jump of
the log gain over a short raised-cosine ramp). The gain multiplies every rendered intensity, so in
log intensity it adds the same amount everywhere: both cameras see it, it carries no depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from evstereo.errors import EvstereoError
from evstereo.synthetic.motion import RigTrajectory
from evstereo.synthetic.primitives import Primitive


class SceneError(EvstereoError, ValueError):
    """No scene fits the parameters (for example a disparity range too narrow for the motion)."""


@dataclass(frozen=True)
class ExposureStep:
    """The log gain rises by ``log_change`` between ``time_s`` and ``time_s + ramp_s`` (raised cosine)."""

    time_s: float
    log_change: float
    ramp_s: float

    def value(self, t_s: float) -> float:
        u = (t_s - self.time_s) / self.ramp_s
        if u <= 0:
            return 0.0
        if u >= 1:
            return self.log_change
        return self.log_change * 0.5 * (1.0 - math.cos(math.pi * u))

    @property
    def max_rate(self) -> float:
        """The largest ``|d value / dt|`` (per second)."""
        return abs(self.log_change) * math.pi / (2 * self.ramp_s)


@dataclass(frozen=True)
class Lighting:
    """Light direction and global gain over time.

    Attributes:
        direction: float64 (3,) unit vector towards the light, world frame.
        log_gain: constant log gain (a dim scene has a negative one).
        flicker_log_amplitude, flicker_hz, flicker_phase: ``A sin(2 pi f t + phase)`` added to the log gain.
        steps: exposure steps.
    """

    direction: np.ndarray = field(default_factory=lambda: np.array([0.3, -0.8, -0.5]) / math.sqrt(0.98))
    log_gain: float = 0.0
    flicker_log_amplitude: float = 0.0
    flicker_hz: float = 0.0
    flicker_phase: float = 0.0
    steps: tuple[ExposureStep, ...] = ()

    def log_gain_at(self, t_s: float) -> float:
        """The log gain at ``t_s``."""
        value = self.log_gain + sum(step.value(t_s) for step in self.steps)
        if self.flicker_log_amplitude:
            value += self.flicker_log_amplitude * math.sin(
                2 * math.pi * self.flicker_hz * t_s + self.flicker_phase
            )
        return value

    def max_log_rate(self, t0_s: float, t1_s: float) -> float:
        """An upper bound of ``|d log gain / dt|`` (per second) over ``[t0_s, t1_s]``."""
        rate = abs(self.flicker_log_amplitude) * 2 * math.pi * self.flicker_hz
        for step in self.steps:
            if t1_s >= step.time_s and t0_s <= step.time_s + step.ramp_s:
                rate += step.max_rate
        return rate


@dataclass(frozen=True)
class Scene:
    """Primitives (backdrops first), the rig's trajectory and the light, planned for ``duration_s`` seconds.

    Attributes:
        surfaces: the primitives (:mod:`evstereo.synthetic.primitives`).
        rig_motion: pose of the left camera over time.
        duration_s: how long the scene was planned (and checked) for.
        lighting: light direction and global gain.
    """

    surfaces: tuple[Primitive, ...]
    rig_motion: RigTrajectory
    duration_s: float
    lighting: Lighting = field(default_factory=Lighting)
