"""Hints of a frame: sparse disparity with a confidence, how training draws them, and their checks.

A frame's hints are :class:`HintMaps`: ``disparity`` float32 (H, W) in pixels of the rectified left
view and ``confidence`` float32 (H, W) in [0, 1], 0 where there is no hint (the disparity is 0
there). They travel in a sample as ``hint_disparity`` and ``hint_confidence`` (1, H, W), cropped,
flipped and padded with the other maps, and the network reads them through the switches of its
config (:mod:`evstereo.models.hints`).

A **hint source** gives a frame's hints: a callable ``source(request, generator) -> HintMaps``
where the :class:`HintRequest` holds what a source may read of the frame (its ground truth, its
event windows) and ``generator`` is the sample's augmentation generator (None outside training:
the source then draws from its own seed and the frame, so that an evaluation sees the same hints
every time). :class:`SimulatedLidar` draws hints from the ground truth as a LiDAR would give them
(density, noise, outliers); the proxy labels of the frame's own events and the training mix of
both are in :mod:`evstereo.guidance` (they need the matcher of :mod:`evstereo.proxy`).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from evstereo.data.config import HintConfig
from evstereo.errors import EvstereoError
from evstereo.events import Events


class HintError(EvstereoError, ValueError):
    """Hints that cannot be right (size, values, frames), named in one line."""


@dataclass(frozen=True)
class HintMaps:
    """Sparse disparity (pixels) and confidence in [0, 1] of the left view, float32 (H, W) each;
    0 confidence (and 0 disparity) where there is no hint."""

    disparity: np.ndarray
    confidence: np.ndarray

    @classmethod
    def empty(cls, height: int, width: int) -> HintMaps:
        return cls(np.zeros((height, width), np.float32), np.zeros((height, width), np.float32))

    @classmethod
    def from_sparse(cls, disparity: np.ndarray, confidence: np.ndarray | None = None) -> HintMaps:
        """Hints from a disparity map with ``nan`` or 0 where there is no hint (confidence 1 where
        there is one, unless ``confidence`` is given)."""
        disparity = np.asarray(disparity, np.float32)
        hinted = np.isfinite(disparity) & (disparity > 0)
        if confidence is None:
            confidence = hinted.astype(np.float32)
        confidence = np.where(hinted, confidence, 0).astype(np.float32)
        return cls(np.where(hinted, disparity, 0).astype(np.float32), confidence)

    @property
    def density(self) -> float:
        """The share of pixels with a hint."""
        return float(np.count_nonzero(self.confidence > 0)) / max(1, self.confidence.size)

    def maps(self) -> dict[str, np.ndarray]:
        return {"hint_disparity": self.disparity, "hint_confidence": self.confidence}


@dataclass(frozen=True)
class HintRequest:
    """What a hint source may read of one frame.

    Attributes:
        sequence: the recording or sequence the frame belongs to.
        frame: the frame's number in it.
        timestamp_us: the frame time.
        file_index: the frame's DSEC file index (the name of its disparity PNG), or ``frame``.
        height, width: the frame size.
        ground_truth: float32 (H, W) disparity in pixels, 0 where invalid; None without it.
        windows: returns the frame's rectified event windows (left, right) as the representation
            was built from them.
    """

    sequence: str
    frame: int
    timestamp_us: int
    file_index: int
    height: int
    width: int
    ground_truth: np.ndarray | None
    windows: Callable[[], tuple[Events, Events]]

    @property
    def name(self) -> str:
        """The frame in words, for messages."""
        return f"{self.sequence} frame {self.frame} ({self.timestamp_us} us)"


def frame_rng(seed: int, request: HintRequest) -> np.random.Generator:
    """A generator fixed by ``seed`` and the frame (its name and time), not by the call order."""
    key = zlib.crc32(f"{request.sequence}@{request.timestamp_us}".encode())
    return np.random.default_rng([int(seed), key])


def sample_rng(generator: torch.Generator | None, seed: int, request: HintRequest) -> np.random.Generator:
    """The numpy generator of a draw: from the torch ``generator`` of a training sample, or fixed
    by the frame (:func:`frame_rng`) when ``None`` (outside training)."""
    if generator is None:
        return frame_rng(seed, request)
    return np.random.default_rng(int(torch.randint(0, 2**62, (), generator=generator)))


@dataclass(frozen=True)
class SimulatedLidar:
    """Hints drawn from the ground truth like a LiDAR's: a share ``density`` of the valid pixels
    (uniformly at random), each with Gaussian noise of ``noise_px`` standard deviation, and a share
    ``outliers`` of them replaced by a disparity drawn uniformly from ``[0, max_disparity)``;
    confidence 1 (a LiDAR says nothing of its own errors). It uses ground truth: results with it
    are labelled so (``gt:DENSITY:NOISE``)."""

    density: float
    noise_px: float = 0.0
    outliers: float = 0.0
    max_disparity: float = 192.0
    seed: int = 0

    def __call__(self, request: HintRequest, generator: torch.Generator | None = None) -> HintMaps:
        rng = sample_rng(generator, self.seed, request)
        return lidar_hints(request, self.density, self.noise_px, self.outliers, self.max_disparity, rng)

    def describe(self) -> str:
        return f"gt:{self.density:g}:{self.noise_px:g} (simulated LiDAR from the ground truth)"


def lidar_hints(
    request: HintRequest,
    density: float,
    noise_px: float,
    outliers: float,
    max_disparity: float,
    rng: np.random.Generator,
) -> HintMaps:
    """:class:`SimulatedLidar`'s draw with the given numbers (see there)."""
    truth = request.ground_truth
    if truth is None:
        raise HintError(f"{request.name}: simulated LiDAR hints need ground truth, and this frame has none")
    candidates = np.flatnonzero((truth > 0) & (truth < max_disparity))
    count = int(round(density * candidates.size))
    hints = HintMaps.empty(request.height, request.width)
    if count == 0:
        return hints
    chosen = rng.choice(candidates, size=count, replace=False)
    values = truth.reshape(-1)[chosen].astype(np.float64)
    if noise_px > 0:
        values = values + rng.normal(0.0, noise_px, count)
    wrong = rng.random(count) < outliers
    values = np.where(wrong, rng.uniform(0, max_disparity, count), values)
    values = np.clip(values, 0, max_disparity)
    hints.disparity.reshape(-1)[chosen] = values
    hints.confidence.reshape(-1)[chosen] = np.where(values > 0, 1.0, 0.0)
    return hints


def draw_lidar_settings(config: HintConfig, rng: np.random.Generator) -> tuple[float, float, float]:
    """(density, noise_px, outliers) of one training sample's simulated LiDAR, drawn from ``config``."""
    low, high = config.density
    density = math.exp(rng.uniform(math.log(low), math.log(high)))
    return density, float(rng.uniform(0, config.noise_px)), float(rng.uniform(0, config.outliers))


def check_hint_maps(hints: HintMaps, height: int, width: int, max_disparity: float, what: str) -> HintMaps:
    """``hints`` if they fit a ``height x width`` frame of a model whose range is ``max_disparity``.

    Raises:
        HintError: naming ``what`` (a file, a frame) and the problem: another size, a confidence
            that is not finite or outside [0, 1], a hinted disparity that is not finite, negative
            or beyond the range.
    """
    for name, array in (("disparity", hints.disparity), ("confidence", hints.confidence)):
        if array.shape != (height, width):
            raise HintError(
                f"{what}: hint {name} is {array.shape[0]}x{array.shape[1] if array.ndim > 1 else ''}"
                f", the frame is {height}x{width}"
            )
    confidence = hints.confidence
    if not np.isfinite(confidence).all() or confidence.min(initial=0) < 0 or confidence.max(initial=0) > 1:
        raise HintError(f"{what}: hint confidence must be finite and in [0, 1]")
    values = hints.disparity[confidence > 0]
    if values.size and not np.isfinite(values).all():
        raise HintError(
            f"{what}: {np.count_nonzero(~np.isfinite(values))} hinted disparities are NaN or infinite"
        )
    if values.size and (values.min() < 0 or values.max() > max_disparity):
        raise HintError(
            f"{what}: hinted disparities must be in [0, {max_disparity:g}] px (the model's range), "
            f"got {float(values.min()):g} to {float(values.max()):g}"
        )
    return hints
