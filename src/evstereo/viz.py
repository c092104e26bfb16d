"""Pictures: colour disparity maps, event images, error maps and the Fig. 4-style panels.

Arrays in, uint8 RGB (H, W, 3) out; PNG files are written atomically. Matplotlib runs on the Agg
backend (no screen needed).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import matplotlib

matplotlib.use("Agg")
import cv2  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from evstereo.io_utils import atomic_output  # noqa: E402

DISPARITY_CMAP = "magma"
ERROR_CMAP = "inferno"
INVALID_RGB = (0, 0, 0)


def colorize(
    values: np.ndarray, vmin: float, vmax: float, cmap: str, valid: np.ndarray | None = None
) -> np.ndarray:
    """Map (H, W) values through a matplotlib colour map: uint8 RGB (H, W, 3); invalid pixels black."""
    values = np.asarray(values, dtype=np.float64)
    scale = max(vmax - vmin, 1e-12)
    normalized = np.clip((values - vmin) / scale, 0.0, 1.0)
    rgb = (plt.get_cmap(cmap)(normalized)[..., :3] * 255).round().astype(np.uint8)
    if valid is not None:
        rgb[~np.asarray(valid, bool)] = INVALID_RGB
    return rgb


def disparity_to_rgb(
    disparity: np.ndarray, max_disparity: float, valid: np.ndarray | None = None
) -> np.ndarray:
    """Colour disparity (H, W) in pixels on [0, max_disparity]: uint8 RGB (H, W, 3)."""
    return colorize(disparity, 0.0, max_disparity, DISPARITY_CMAP, valid)


def event_image_rgb(counts: np.ndarray) -> np.ndarray:
    """Event picture from per-polarity counts (2, H, W) ([0] OFF, [1] ON): ON red, OFF blue, on white."""
    off, on = (np.asarray(c, np.float64) for c in counts)
    rgb = np.full(off.shape + (3,), 255, np.uint8)
    rgb[(on > 0) & (on >= off)] = (220, 30, 30)
    rgb[(off > 0) & (off > on)] = (30, 60, 220)
    return rgb


def write_rgb_png(path: str | os.PathLike, rgb: np.ndarray) -> Path:
    """Write uint8 RGB (H, W, 3) as PNG, atomically."""
    path = Path(path)
    with atomic_output(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)):
            raise OSError(f"{path}: could not write PNG")
    return path


@dataclass(frozen=True)
class Panel:
    """One image of a figure: an array and how to show it."""

    title: str
    image: np.ndarray
    cmap: str | None = None
    vmin: float | None = None
    vmax: float | None = None
    colorbar: str | None = None


def save_panels(path: str | os.PathLike, panels: Sequence[Panel], columns: int = 3, title: str = "") -> Path:
    """Lay ``panels`` out in a grid with colour bars and save as PNG (atomically)."""
    rows = (len(panels) + columns - 1) // columns
    height, width = panels[0].image.shape[:2]
    cell = 3.2
    fig, axes = plt.subplots(
        rows, columns, figsize=(cell * columns * max(width / height, 0.5), cell * rows), squeeze=False
    )
    for ax in axes.ravel():
        ax.axis("off")
    for ax, panel in zip(axes.ravel(), panels):
        cmap = None
        if panel.cmap is not None:
            cmap = plt.get_cmap(panel.cmap).with_extremes(bad="black")
        shown = ax.imshow(panel.image, cmap=cmap, vmin=panel.vmin, vmax=panel.vmax, interpolation="nearest")
        ax.set_title(panel.title, fontsize=9)
        if panel.colorbar:
            fig.colorbar(shown, ax=ax, fraction=0.046, pad=0.02).set_label(panel.colorbar, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def result_panels(
    counts: np.ndarray,
    eaa: np.ndarray | None,
    motion: np.ndarray,
    prediction: np.ndarray,
    target: np.ndarray | None,
    valid: np.ndarray | None,
    max_disparity: float,
    max_error: float = 5.0,
) -> list[Panel]:
    """The panels of paper Fig. 4: event image, E_EAA, motion map, prediction, ground truth, error.

    Args:
        counts: (2, H, W) per-polarity counts of the left window.
        eaa: (H, W) left E_EAA in [-1, 1], or None (shown as absent).
        motion: (H, W) left motion confidence map in [0, 1].
        prediction: (H, W) predicted disparity; target, valid: ground truth (H, W) or None.
        max_disparity: top of the shared disparity scale; max_error: top of the error scale (px).
    """
    panels = [Panel("left events (ON red, OFF blue)", event_image_rgb(counts))]
    if eaa is not None:
        panels.append(Panel("E_EAA (left)", eaa, "bwr", -1.0, 1.0, "E_EAA"))
    panels.append(Panel("motion confidence (left)", motion, "gray", 0.0, 1.0, "confidence"))
    panels.append(Panel("predicted disparity", prediction, DISPARITY_CMAP, 0.0, max_disparity, "px"))
    if target is not None and valid is not None:
        shown_target = np.where(valid, target, np.nan)
        panels.append(Panel("ground truth", shown_target, DISPARITY_CMAP, 0.0, max_disparity, "px"))
        error = np.where(valid, np.abs(prediction - target), np.nan)
        panels.append(Panel("|error| (black: no ground truth)", error, ERROR_CMAP, 0.0, max_error, "px"))
    return panels


class FrameArrays(Protocol):
    """One predicted frame, as the figures read it (:class:`evstereo.training.evaluation.FramePrediction`).

    ``left_mes`` (L, H, W); ``disparity``, ``left_motion`` (H, W); ``eaa_left`` (H, W) or None;
    ``target``, ``valid`` (H, W) or None (no ground truth).
    """

    sequence: str
    timestamp_us: int
    left_mes: np.ndarray
    left_motion: np.ndarray
    eaa_left: np.ndarray | None
    disparity: np.ndarray
    target: np.ndarray | None
    valid: np.ndarray | None


def newest_polarity_image(mes: np.ndarray) -> np.ndarray:
    """(2, H, W) OFF / ON indicator of the newest event per pixel, from MES channel 0 (L, H, W)."""
    return np.stack([(mes[0] < 0), (mes[0] > 0)]).astype(np.float32)


def frame_figure(frame: FrameArrays, path: str | os.PathLike, max_disparity: float) -> Path:
    """Write the paper Fig. 4 panels of one frame to ``path``."""
    panels = result_panels(
        newest_polarity_image(frame.left_mes),
        frame.eaa_left,
        frame.left_motion,
        frame.disparity,
        frame.target,
        frame.valid,
        max_disparity,
    )
    return save_panels(path, panels, columns=3, title=f"{frame.sequence} @ {frame.timestamp_us} us")


def network_input_figure(frame: FrameArrays, path: str | os.PathLike) -> Path:
    """What the network sees of one frame (left view), written to ``path``.

    Up to four MES channels of ``frame.left_mes`` (L, H, W) (the first, the last and two between),
    the motion map ``frame.left_motion`` (H, W) and, when the model has one, E_EAA (H, W).
    """
    mes = frame.left_mes
    levels = sorted({0, mes.shape[0] // 3, (2 * mes.shape[0]) // 3, mes.shape[0] - 1})
    panels = [
        Panel(f"MES channel {level} (newest N_e/{2**level} events)", mes[level], "bwr", -1.0, 1.0, "polarity")
        for level in levels
    ]
    panels.append(Panel("motion confidence map M", frame.left_motion, "gray", 0.0, 1.0, "confidence"))
    if frame.eaa_left is not None:
        panels.append(Panel("E_EAA = sum_l W_l * MES_l", frame.eaa_left, "bwr", -1.0, 1.0, "E_EAA"))
    return save_panels(
        path, panels, columns=3, title=f"network input, {frame.sequence} @ {frame.timestamp_us} us"
    )
