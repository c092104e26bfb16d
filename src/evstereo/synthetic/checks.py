"""The checks that the synthetic generator's configuration sections run in their ``__post_init__``.

Each helper raises :class:`SynthConfigError` (a :class:`~evstereo.config.ConfigError`) naming the
parameter by its dotted path, ``planes.num_objects`` say, with the value and what it must be.
"""

from __future__ import annotations

import math
from dataclasses import fields

from evstereo.config import ConfigError

# The ground truth PNG stores round(256 d), 0 meaning invalid: the smallest disparity it keeps.
MIN_STORABLE_DISPARITY_PX = 1.0 / 256


class SynthConfigError(ConfigError):
    """A generation parameter with an impossible value; the message names the parameter."""


def fail(name: str, value, requirement: str) -> None:
    raise SynthConfigError(f"{name} must be {requirement}, got {value!r}")


def check_finite(section, prefix: str) -> None:
    """Every float of ``section``'s own fields (not those of nested sections) is finite."""
    for f in fields(section):
        value = getattr(section, f.name)
        items = value if isinstance(value, (tuple, list)) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in items):
            fail(f"{prefix}{f.name}", value, "finite")


def positive(name: str, value) -> None:
    if not value > 0:
        fail(name, value, "> 0")


def non_negative(name: str, value) -> None:
    if not value >= 0:
        fail(name, value, ">= 0")


def fraction(name: str, value) -> None:
    if not 0 <= value <= 1:
        fail(name, value, "in [0, 1]")


def value_range(name: str, value, low_bound=None) -> None:
    """``value`` is a ``(low, high)`` pair with ``low <= high`` (and ``low > low_bound`` if given)."""
    low, high = value
    if not low <= high:
        fail(name, value, "a (low, high) pair with low <= high")
    if low_bound is not None and not low > low_bound:
        fail(name, value, f"a range above {low_bound}")


def count_range(name: str, value) -> None:
    value_range(name, value)
    non_negative(name, value[0])
