"""Density augmentation of training windows: a jittered window size and independent event dropout.

Cameras, scenes and sensors differ in how many events they fire for the same motion. Two draws per
training sample make a network robust to it (``data.density_jitter``, ``data.event_dropout``):

* the count window's N_e is multiplied by a factor drawn log-uniformly from ``density_jitter``
  (both cameras alike: the scene is denser or sparser);
* each camera then drops a share of its window's events drawn uniformly from ``[0, event_dropout]``,
  independently of the other (one camera fires less than the other).

Both happen on the rectified events, before the MES codes are built, so they cannot come from the
representation cache.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.representation import FrameRepresentation, camera_representation
from evstereo.data.source import StereoEventSource
from evstereo.events import Events


@dataclass(frozen=True)
class DensityDraw:
    """The density augmentation of one sample.

    Attributes:
        scale: factor on the window's size (N_e for count windows, ``window_us`` for time windows).
        drop_left, drop_right: share of each camera's window events dropped, in [0, 1).
        seed: seed of the dropout's choice of events.
    """

    scale: float = 1.0
    drop_left: float = 0.0
    drop_right: float = 0.0
    seed: int = 0


def draw_density(config: DataConfig, generator: torch.Generator | None = None) -> DensityDraw:
    """A :class:`DensityDraw` for one sample from ``config.density_jitter`` and ``config.event_dropout``."""
    low, high = config.density_jitter
    u = torch.rand(4, generator=generator, dtype=torch.float64).tolist()
    scale = math.exp(math.log(low) + u[0] * (math.log(high) - math.log(low)))
    seed = int(torch.randint(0, 2**31 - 1, (), generator=generator))
    return DensityDraw(scale, u[1] * config.event_dropout, u[2] * config.event_dropout, seed)


def scaled_representation(
    config: RepresentationConfig, scale: float, height: int, width: int
) -> RepresentationConfig:
    """``config`` with its window ``scale`` times as large over a ``height x width`` image (an
    absolute ``num_events`` or ``window_us``, at least 1)."""
    if config.window == "time":
        return dataclasses.replace(config, window_us=max(1, round(config.window_us * scale)))
    return dataclasses.replace(config, num_events=max(1, round(config.events_for(height, width) * scale)))


def drop_events(events: Events, share: float, rng: np.random.Generator) -> Events:
    """``events`` without a random ``share`` of them (each kept with probability ``1 - share``)."""
    if share <= 0 or len(events) == 0:
        return events
    return events.masked(rng.random(len(events)) >= share)


def density_augmented_representation(
    source: StereoEventSource, timestamp_us: int, config: RepresentationConfig, draw: DensityDraw
) -> FrameRepresentation:
    """MES codes and motion maps of both cameras' windows before ``timestamp_us`` with the
    window scaled by ``draw.scale`` and each camera's events thinned by its dropout share."""
    scaled = scaled_representation(config, draw.scale, source.height, source.width)
    rng = np.random.default_rng(draw.seed)
    left, right = source.windows(timestamp_us, scaled)
    left, right = drop_events(left, draw.drop_left, rng), drop_events(right, draw.drop_right, rng)
    (left_code, left_motion), (right_code, right_motion) = (
        camera_representation(events, source.height, source.width, config) for events in (left, right)
    )
    return FrameRepresentation(left_code, right_code, left_motion, right_motion, len(left), len(right))
