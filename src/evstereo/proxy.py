"""Confident proxy labels: sparse disparity from classical matching of event images, and its confidence.

Adapting a network to a rig without ground truth needs labels that are few but right. The matcher
compares the two cameras' event count images (both polarities, Gaussian-blurred as for SGBM,
:func:`~evstereo.baselines.count_image_8bit`) by zero-mean normalised cross-correlation (ZNCC) over
square windows, for every disparity ``0 .. max_disparity - 1``, and keeps a pixel only if it passes
every test:

* **events at the pixel**: the left pixel itself has at least ``min_events`` events (a pixel without
  events beside a depth edge takes the edge's disparity: the window "fattens" foreground objects);
* **texture**: the left window holds events (its standard deviation is above ``min_std``);
* **match quality**: the best ZNCC is at least ``min_zncc``;
* **uniqueness**: the best cost ``1 - ZNCC`` is below ``uniqueness`` times the best cost outside
  one pixel of the winner (a repeated texture has two near-equal minima);
* **left-right consistency**: the right image, matched to the left, lands within ``lr_tolerance``
  pixels of the same disparity;
* **two window sizes**: the match with the small window (``radii[0]``) and the large one
  (``radii[1]``) agree within ``agreement`` pixels (the small window alone follows noise, the
  large one alone blurs depth edges).

The disparity kept is the small window's, refined to sub-pixel precision by a parabola through the
costs around the winner. The confidence of a kept pixel is ``1 - best cost / second cost`` of the
small window (0 elsewhere), the margin the uniqueness test measures.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from evstereo.baselines import count_image_8bit
from evstereo.config import ConfigError
from evstereo.errors import InvalidArgumentError

#: ``max_disparity`` above this is refused (the cost volume holds one float per pixel and disparity).
MAX_PROXY_DISPARITY = 512


@dataclass(frozen=True)
class ProxyParams:
    """Settings of :func:`proxy_labels` (see the module docstring for each test).

    The defaults were chosen on the test frames of the synthetic ``demo`` set (``docs/adapt.md``):
    windows of 7x7 and 17x17 pixels, ZNCC >= 0.8, cost ratio <= 0.7, left-right and window
    agreement within half a pixel.
    """

    radii: tuple[int, int] = (3, 8)
    blur_sigma: float = 1.0
    percentile: float = 99.0
    min_std: float = 4.0
    min_events: int = 1
    min_zncc: float = 0.8
    uniqueness: float = 0.7
    lr_tolerance: float = 0.5
    agreement: float = 0.5

    def __post_init__(self) -> None:
        if len(self.radii) != 2 or not 1 <= self.radii[0] <= self.radii[1] <= 32:
            raise ConfigError(
                f"proxy radii must be two window radii 1 <= small <= large <= 32, got {self.radii}"
            )
        if not 0 < self.uniqueness <= 1:
            raise ConfigError(f"proxy uniqueness must be in (0, 1], got {self.uniqueness}")
        if not -1 <= self.min_zncc <= 1:
            raise ConfigError(f"proxy min_zncc must be in [-1, 1], got {self.min_zncc}")


@dataclass(frozen=True)
class ProxyLabels:
    """Sparse disparity of the left view and its confidence.

    Attributes:
        disparity: float32 (H, W) pixels, ``nan`` where no label is kept.
        confidence: float32 (H, W) in [0, 1], 0 where no label is kept.
    """

    disparity: np.ndarray
    confidence: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """bool (H, W): where a label is kept."""
        return np.isfinite(self.disparity)

    @property
    def density(self) -> float:
        """The share of pixels with a label."""
        return float(self.valid.mean())


def _box_mean(image: np.ndarray, radius: int) -> np.ndarray:
    size = 2 * radius + 1
    return cv2.boxFilter(image, cv2.CV_32F, (size, size), normalize=True, borderType=cv2.BORDER_REPLICATE)


def zncc_volume(left: np.ndarray, right: np.ndarray, max_disparity: int, radius: int) -> np.ndarray:
    """ZNCC of left pixel ``(y, x)`` with right pixel ``(y, x - d)``: float32 (D, H, W), ``-inf``
    where ``x - d`` leaves the image or a window has no variance.

    Args:
        left, right: float32 (H, W) images.
        max_disparity: D, the disparities ``0 .. D - 1``.
        radius: the window is ``(2 radius + 1)`` pixels square.
    """
    height, width = left.shape
    mean_left = _box_mean(left, radius)
    std_left = np.sqrt(np.maximum(_box_mean(left * left, radius) - mean_left**2, 0))
    mean_right = _box_mean(right, radius)
    std_right = np.sqrt(np.maximum(_box_mean(right * right, radius) - mean_right**2, 0))
    volume = np.full((max_disparity, height, width), -np.inf, np.float32)
    for d in range(min(max_disparity, width)):
        shifted = np.zeros_like(right)
        shifted[:, d:] = right[:, : width - d]
        cross = _box_mean(left * shifted, radius)
        std_r = np.zeros_like(std_right)
        std_r[:, d:] = std_right[:, : width - d]
        mean_r = np.zeros_like(mean_right)
        mean_r[:, d:] = mean_right[:, : width - d]
        denominator = std_left * std_r
        score = (cross - mean_left * mean_r) / np.maximum(denominator, 1e-6)
        score[denominator < 1e-6] = -np.inf
        score[:, : d + radius] = -np.inf  # the shifted window reaches outside the right image
        volume[d] = score
    return volume


def right_view_volume(volume: np.ndarray) -> np.ndarray:
    """The left-referenced volume (D, H, W) re-indexed for the right view: ``[d, y, x]`` scores
    right pixel ``(y, x)`` with left pixel ``(y, x + d)``."""
    out = np.full_like(volume, -np.inf)
    width = volume.shape[-1]
    for d in range(volume.shape[0]):
        out[d, :, : width - d] = volume[d, :, d:]
    return out


@dataclass(frozen=True)
class _Match:
    disparity: np.ndarray  # float32 (H, W), sub-pixel
    winner: np.ndarray  # int (H, W)
    best: np.ndarray  # float32 (H, W) best ZNCC
    margin: np.ndarray  # float32 (H, W) 1 - best cost / second cost


def _winner_take_all(volume: np.ndarray) -> _Match:
    num, height, width = volume.shape
    winner = np.argmax(volume, axis=0)
    rows, cols = np.mgrid[0:height, 0:width]
    best = volume[winner, rows, cols]
    masked = volume.copy()
    for offset in (-1, 0, 1):
        index = np.clip(winner + offset, 0, num - 1)
        masked[index, rows, cols] = -np.inf
    second = masked.max(axis=0)
    cost_best = 1.0 - best
    cost_second = 1.0 - second
    with np.errstate(invalid="ignore", divide="ignore"):
        margin = np.where(np.isfinite(cost_second), 1.0 - cost_best / np.maximum(cost_second, 1e-6), 1.0)
    below = volume[np.clip(winner - 1, 0, num - 1), rows, cols]
    above = volume[np.clip(winner + 1, 0, num - 1), rows, cols]
    with np.errstate(invalid="ignore"):
        curvature = below - 2 * best + above
    inner = (winner > 0) & (winner < num - 1) & np.isfinite(below) & np.isfinite(above) & (curvature < 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.where(inner, 0.5 * (below - above) / np.where(inner, curvature, 1.0), 0.0)
    disparity = winner + np.clip(offset, -0.5, 0.5)
    return _Match(disparity.astype(np.float32), winner, best.astype(np.float32), margin.astype(np.float32))


def _left_right_consistent(left: _Match, right: _Match, tolerance: float) -> np.ndarray:
    height, width = left.winner.shape
    columns = np.arange(width)[None, :] - left.winner
    inside = columns >= 0
    rows = np.repeat(np.arange(height)[:, None], width, axis=1)
    back = right.disparity[rows, np.clip(columns, 0, width - 1)]
    return inside & (np.abs(back - left.disparity) <= tolerance)


def proxy_labels(
    left_counts: np.ndarray, right_counts: np.ndarray, max_disparity: int, params: ProxyParams = ProxyParams()
) -> ProxyLabels:
    """Confident sparse disparity of the left view from two cameras' event counts.

    Args:
        left_counts, right_counts: events per pixel, (2, H, W) per polarity or (H, W), of the
            rectified windows (:func:`~evstereo.events.event_count_images`).
        max_disparity: the disparities searched are ``0 .. max_disparity - 1``.
        params: the tests' settings.

    Returns:
        :class:`ProxyLabels` (H, W).

    Raises:
        ValueError: images of different shapes, or ``max_disparity`` outside 1..512.
    """
    if np.shape(left_counts) != np.shape(right_counts):
        raise InvalidArgumentError(f"left counts are {np.shape(left_counts)}, right {np.shape(right_counts)}")
    if not 1 <= int(max_disparity) <= MAX_PROXY_DISPARITY:
        raise InvalidArgumentError(f"max_disparity must be in 1..{MAX_PROXY_DISPARITY}, got {max_disparity}")
    left = count_image_8bit(left_counts, params.blur_sigma, params.percentile).astype(np.float32)
    right = count_image_8bit(right_counts, params.blur_sigma, params.percentile).astype(np.float32)
    matches = []
    for radius in params.radii:
        volume = zncc_volume(left, right, int(max_disparity), radius)
        matches.append((_winner_take_all(volume), _winner_take_all(right_view_volume(volume))))
    (small, small_right), (large, _) = matches
    std_left = np.sqrt(
        np.maximum(_box_mean(left * left, params.radii[0]) - _box_mean(left, params.radii[0]) ** 2, 0)
    )
    own_events = np.asarray(left_counts).reshape(-1, *left.shape).sum(axis=0)
    keep = (
        (own_events >= params.min_events)
        & (std_left >= params.min_std)
        & (small.best >= params.min_zncc)
        & (small.margin >= 1.0 - params.uniqueness)
        & _left_right_consistent(small, small_right, params.lr_tolerance)
        & (np.abs(small.disparity - large.disparity) <= params.agreement)
    )
    disparity = np.where(keep, small.disparity, np.nan).astype(np.float32)
    confidence = np.where(keep, np.clip(small.margin, 0, 1), 0).astype(np.float32)
    return ProxyLabels(disparity, confidence)
