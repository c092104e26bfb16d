"""A picture of a written sequence: left and right events before a few ground-truth times, and the
ground-truth disparity in colour with a colour bar. It is drawn from the files on disk (read back
with the package's DSEC readers), so it also shows what a reader of the data set will see.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from evstereo.data import layout
from evstereo.data.layout import CAMERAS
from evstereo.disparity_io import read_disparity_png
from evstereo.events import DsecEventReader, event_count_images
from evstereo.io_utils import atomic_output

PREVIEW_WINDOW_US = 50_000
PREVIEW_ROWS = 3


def event_image(counts: np.ndarray) -> np.ndarray:
    """RGB picture of per-polarity event counts (2, H, W): white background, ON red, OFF blue.

    Returns float32 (H, W, 3) in [0, 1]; a pixel with as many ON as OFF events is black.
    """
    off, on = counts
    image = np.ones((*on.shape, 3), np.float32)
    image[on > off] = (0.85, 0.1, 0.1)
    image[off > on] = (0.1, 0.25, 0.9)
    image[(on == off) & (on > 0)] = (0.0, 0.0, 0.0)
    return image


def write_preview(
    sequence_dir: str | os.PathLike,
    path: str | os.PathLike,
    height: int,
    width: int,
    window_us: int = PREVIEW_WINDOW_US,
    num_rows: int = PREVIEW_ROWS,
) -> Path:
    """PNG grid for one sequence: a row per chosen map (the first one, which has no events, excluded).

    Columns: left events, right events (both from the ``window_us`` before the map), disparity.
    """
    sequence_dir = Path(sequence_dir)
    timestamps = np.loadtxt(layout.timestamps_path(sequence_dir), dtype=np.int64, ndmin=1)
    numbers = np.unique(
        np.linspace(1, len(timestamps) - 1, min(num_rows, len(timestamps) - 1)).round().astype(int)
    )
    readers = {
        camera: DsecEventReader(layout.events_path(sequence_dir, camera), height, width) for camera in CAMERAS
    }
    panel = 3.0
    aspect = height / width
    # A bare Figure (no pyplot): nothing global, such as the backend, is touched.
    figure = Figure(figsize=(3 * panel + 1.0, len(numbers) * panel * aspect + 0.6))
    axes = figure.subplots(len(numbers), 3, squeeze=False)
    colormap = matplotlib.colormaps["turbo"].with_extremes(bad="black")
    for row, number in zip(axes, numbers):
        t = int(timestamps[number])
        for ax, camera in zip(row[:2], CAMERAS):
            events = readers[camera].read_window(t - window_us, t)
            ax.imshow(event_image(event_count_images(events, height, width)), interpolation="nearest")
            ax.set_title(f"{camera}: {len(events)} events, {window_us // 1000} ms", fontsize=8)
        disparity = read_disparity_png(
            layout.disparity_path(sequence_dir, layout.file_index(number)), (height, width)
        )
        shown = row[2].imshow(np.ma.masked_equal(disparity, 0), cmap=colormap, interpolation="nearest")
        row[2].set_title(f"disparity (px) at t = {t} us", fontsize=8)
        colorbar = figure.colorbar(shown, ax=row[2], fraction=0.046, pad=0.04)
        colorbar.ax.tick_params(labelsize=7)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    for reader in readers.values():
        reader.close()
    figure.suptitle(f"{sequence_dir.name} (black: invalid disparity; red ON, blue OFF)", fontsize=9)
    figure.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        figure.savefig(tmp, dpi=110)
    return path


def write_overview(
    root: str | os.PathLike,
    sequences: dict[str, str],
    path: str | os.PathLike,
    window_us: int = PREVIEW_WINDOW_US,
) -> Path:
    """One row per scene family: left events, right events and disparity at the middle map of one of
    its sequences. ``sequences``: family -> ``split/name`` of the sequence to show."""
    root = Path(root)
    panel = 3.0
    rows = list(sequences.items())
    figure = Figure(figsize=(3 * panel + 1.0, len(rows) * panel * 0.8 + 0.6))
    axes = figure.subplots(len(rows), 3, squeeze=False)
    colormap = matplotlib.colormaps["turbo"].with_extremes(bad="black")
    for row, (family, relative) in zip(axes, rows):
        sequence_dir = root / relative
        timestamps = np.loadtxt(layout.timestamps_path(sequence_dir), dtype=np.int64, ndmin=1)
        number = max(1, len(timestamps) // 2)
        t = int(timestamps[number])
        disparity_file = layout.disparity_path(sequence_dir, layout.file_index(number))
        raw = cv2_shape(disparity_file)
        height, width = raw
        for ax, camera in zip(row[:2], CAMERAS):
            with DsecEventReader(layout.events_path(sequence_dir, camera), height, width) as reader:
                events = reader.read_window(t - window_us, t)
            ax.imshow(event_image(event_count_images(events, height, width)), interpolation="nearest")
            ax.set_title(f"{family}: {camera}, {len(events)} events", fontsize=8)
        disparity = read_disparity_png(disparity_file, (height, width))
        shown = row[2].imshow(np.ma.masked_equal(disparity, 0), cmap=colormap, interpolation="nearest")
        row[2].set_title(f"{family}: disparity (px), {sequence_dir.name}", fontsize=8)
        figure.colorbar(shown, ax=row[2], fraction=0.046, pad=0.04).ax.tick_params(labelsize=7)
        for ax in row:
            ax.set_xticks([])
            ax.set_yticks([])
    figure.suptitle(
        "scene families (black: invalid disparity; red ON, blue OFF; 50 ms of events)", fontsize=9
    )
    figure.tight_layout()
    path = Path(path)
    with atomic_output(path) as tmp:
        figure.savefig(tmp, dpi=110)
    return path


def cv2_shape(png: Path) -> tuple[int, int]:
    """(height, width) of a disparity PNG."""
    import cv2

    image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise OSError(f"{png}: cannot read")
    return image.shape[:2]
