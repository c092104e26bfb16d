"""One picture per frame for videos: the events, the disparity and the depth side by side, scales
fixed for the whole video, with colour bars and the frame's timestamp written on it.

Drawn with OpenCV (no figure per frame), from the colour maps of :mod:`evstereo.viz`. Arrays in,
uint8 RGB (H', W', 3) out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from evstereo.viz import DISPARITY_CMAP, ERROR_CMAP, colorize, event_image_rgb

DEPTH_CMAP = "viridis"
BAR_WIDTH = 16
BAR_LABELS_WIDTH = 56
TITLE_HEIGHT = 22
HEADER_HEIGHT = 26
TICKS = 5
BACKGROUND = (255, 255, 255)
TEXT = (20, 20, 20)
FONT = cv2.FONT_HERSHEY_SIMPLEX


@dataclass(frozen=True)
class Scale:
    """A fixed colour scale: ``cmap`` over ``[low, high]`` in ``unit``."""

    low: float
    high: float
    cmap: str
    unit: str


def polarity_rgb(polarity: np.ndarray) -> np.ndarray:
    """The event picture (ON red, OFF blue, on white) of (H, W) polarities of the newest event per
    pixel: +1 ON, -1 OFF, 0 none."""
    polarity = np.asarray(polarity)
    return event_image_rgb(np.stack([polarity < 0, polarity > 0]))


def _text(image: np.ndarray, text: str, origin: tuple[int, int], scale: float) -> None:
    cv2.putText(image, text, origin, FONT, scale, TEXT, 1, cv2.LINE_AA)


def colour_bar(height: int, scale: Scale, font_scale: float = 0.4) -> np.ndarray:
    """A vertical colour bar (``scale.high`` at the top) with :data:`TICKS` labelled ticks and the unit:
    uint8 RGB (height, BAR_WIDTH + BAR_LABELS_WIDTH, 3)."""
    strip = np.full((height, BAR_WIDTH + BAR_LABELS_WIDTH, 3), BACKGROUND, np.uint8)
    values = np.linspace(scale.high, scale.low, height)[:, None].repeat(BAR_WIDTH - 4, 1)
    strip[:, 2 : BAR_WIDTH - 2] = colorize(values, scale.low, scale.high, scale.cmap)
    for tick in range(TICKS):
        y = round(tick * (height - 1) / (TICKS - 1))
        value = scale.high - tick * (scale.high - scale.low) / (TICKS - 1)
        strip[y, BAR_WIDTH - 2 : BAR_WIDTH + 2] = TEXT
        baseline = int(np.clip(y + 4, 10, height - 2))
        _text(strip, f"{value:.3g}", (BAR_WIDTH + 4, baseline), font_scale)
    return strip


def _font_scale(width: int) -> float:
    return float(np.clip(width / 1200, 0.35, 0.55))


def panel(image: np.ndarray, title: str, scale: Scale | None = None) -> np.ndarray:
    """``image`` (uint8 RGB (H, W, 3)) under a title strip, with the colour bar of ``scale`` beside it."""
    height, width = image.shape[:2]
    font = _font_scale(width)
    parts = [image] if scale is None else [image, colour_bar(height, scale, font)]
    body = np.concatenate(parts, axis=1)
    top = np.full((TITLE_HEIGHT, body.shape[1], 3), BACKGROUND, np.uint8)
    label = title if scale is None else f"{title} ({scale.unit})"
    _text(top, label, (4, TITLE_HEIGHT - 7), font)
    return np.concatenate([top, body], axis=0)


def side_by_side(panels: Sequence[np.ndarray], header: str) -> np.ndarray:
    """Panels of one height in a row, under a header line (the frame's time): uint8 RGB."""
    row = np.concatenate(list(panels), axis=1)
    top = np.full((HEADER_HEIGHT, row.shape[1], 3), BACKGROUND, np.uint8)
    _text(top, header, (6, HEADER_HEIGHT - 8), max(0.45, _font_scale(panels[0].shape[1])))
    return np.concatenate([top, row], axis=0)


def scaled(values: np.ndarray, scale: Scale, valid: np.ndarray | None = None) -> np.ndarray:
    """``values`` (H, W) coloured on ``scale``; pixels outside ``valid`` black."""
    return colorize(values, scale.low, scale.high, scale.cmap, valid)


def disparity_scale(max_disparity: float) -> Scale:
    return Scale(0.0, float(max_disparity), DISPARITY_CMAP, "px")


def depth_scale(depth_range: tuple[float, float]) -> Scale:
    return Scale(float(depth_range[0]), float(depth_range[1]), DEPTH_CMAP, "m")


def frame_header(index: int, timestamp_us: int, first_us: int | None = None) -> str:
    """``frame 12   t = 913,816,000 us (+1.200 s)``: the recording's clock, and the time since ``first_us``."""
    since = "" if first_us is None else f"   (+{(timestamp_us - first_us) / 1e6:.3f} s)"
    return f"frame {index}   t = {timestamp_us:,} us{since}"


def prediction_view(
    polarity: np.ndarray | None,
    disparity: np.ndarray,
    max_disparity: float,
    depth: np.ndarray | None = None,
    depth_range: tuple[float, float] | None = None,
    header: str = "",
) -> np.ndarray:
    """What ``predict --video`` shows of a frame: the left events, the disparity and (with a
    calibration) the depth, each on its fixed scale, black where there is no estimate.

    Args:
        polarity: (H, W) newest event polarity per pixel (+1, -1, 0), or None (no events panel).
        disparity: (H, W) pixels; depth: (H, W) metres, 0 where none, with ``depth_range`` (near, far).
    """
    panels = []
    if polarity is not None:
        panels.append(panel(polarity_rgb(polarity), "left events (ON red, OFF blue)"))
    scale = disparity_scale(max_disparity)
    panels.append(panel(scaled(disparity, scale), "disparity", scale))
    if depth is not None:
        if depth_range is None:
            raise ValueError("a depth panel needs its depth_range")
        scale = depth_scale(depth_range)
        panels.append(panel(scaled(depth, scale, depth > 0), "depth", scale))
    return side_by_side(panels, header)


def evaluation_view(
    polarity: np.ndarray,
    disparity: np.ndarray,
    target: np.ndarray,
    valid: np.ndarray,
    max_disparity: float,
    max_error: float = 5.0,
    header: str = "",
) -> np.ndarray:
    """What ``evaluate --video`` shows of a frame: the left events, the predicted disparity, the
    ground truth and the absolute error, black where there is no ground truth.

    Args:
        polarity: (H, W) newest event polarity per pixel; disparity, target: (H, W) pixels;
        valid: (H, W) bool, where the ground truth holds.
    """
    disparity_px = disparity_scale(max_disparity)
    error = Scale(0.0, float(max_error), ERROR_CMAP, "px")
    panels = [
        panel(polarity_rgb(polarity), "left events (ON red, OFF blue)"),
        panel(scaled(disparity, disparity_px), "predicted disparity", disparity_px),
        panel(scaled(target, disparity_px, valid), "ground truth", disparity_px),
        panel(scaled(np.abs(disparity - target), error, valid), "|error|", error),
    ]
    return side_by_side(panels, header)
