"""The fast mode of ``predict``, ``--follow``, the stream and ONNX export: the network runs at a lower
internal resolution and its disparity is brought back to the frame's.

At scale ``s`` (:data:`FAST_SCALE`) a frame of H x W rectified pixels is predicted at
``round(s H) x round(s W)``: each event of the window moves to the pixel of the smaller grid that
holds it (``x * w // W``, ``y * h // H``), the MES and motion map are made there, the network runs on
about ``s^2`` of the pixels, and its disparity, in pixels of the small grid, is resized bilinearly to
H x W and multiplied by ``W / w``. A count window given per pixel (``events_per_pixel``) is taken at
the small grid's size, so the network sees the density it was trained on; an absolute ``num_events``
and a time window are kept as they are. The trade (speed against MAE and 1PE, on the synthetic test
sets) is measured in docs/performance.md.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
import torch.nn.functional as F

from evstereo.data import RepresentationConfig
from evstereo.data.layout import CAMERAS
from evstereo.data.source import NETWORK_INPUTS
from evstereo.events import Events, mes_and_motion

#: The internal resolution of the fast mode, as a share of the frame's width and height.
FAST_SCALE = 0.5


def internal_size(height: int, width: int, scale: float = FAST_SCALE) -> tuple[int, int]:
    """(h, w) of the grid the network runs on for an H x W frame (at least 1 x 1).

    >>> internal_size(480, 640)
    (240, 320)
    """
    return max(1, round(scale * height)), max(1, round(scale * width))


def internal_window(config: RepresentationConfig, height: int, width: int) -> RepresentationConfig:
    """``config`` with a per-pixel count window fixed at the internal grid's size (h, w)."""
    if config.window != "count" or config.num_events is not None:
        return config
    return dataclasses.replace(config, num_events=config.events_for(height, width))


def events_on_grid(events: Events, height: int, width: int) -> Events:
    """``events`` moved to an ``height x width`` grid over the same image (each to the pixel holding it)."""
    x = (events.x.astype(np.int64) * width // events.width).astype(np.uint16)
    y = (events.y.astype(np.int64) * height // events.height).astype(np.uint16)
    return Events.unchecked(x, y, events.t, events.p, height, width)


def internal_network_input(
    windows: tuple[Events, Events], config: RepresentationConfig, height: int, width: int, device
) -> dict[str, torch.Tensor]:
    """The network input of two rectified windows on the (h, w) internal grid: ``left_mes``,
    ``right_mes`` float32 (1, L, h, w) and ``left_motion``, ``right_motion`` (1, 1, h, w)."""
    tensors = {}
    for camera, events in zip(CAMERAS, windows):
        mes, motion = mes_and_motion(
            events_on_grid(events, height, width), height, width, config.num_channels, None, config.tau_us
        )
        tensors[f"{camera}_mes"] = torch.from_numpy(mes)[None].to(device)
        tensors[f"{camera}_motion"] = torch.from_numpy(motion)[None].to(device)
    return {key: tensors[key] for key in NETWORK_INPUTS}


def to_frame_disparity(disparity: np.ndarray, height: int, width: int) -> np.ndarray:
    """A disparity of the internal grid, float32 (h, w) in its pixels -> float32 (H, W) in the frame's."""
    small = torch.from_numpy(np.ascontiguousarray(disparity))[None, None]
    resized = F.interpolate(small, size=(height, width), mode="bilinear", align_corners=False)
    return (resized[0, 0] * (width / disparity.shape[1])).numpy()


def to_frame_grid(values: np.ndarray, height: int, width: int) -> np.ndarray:
    """A per-pixel map of the internal grid (h, w) -> (H, W), each frame pixel taking the grid pixel
    that holds it (nearest; for the polarity picture of the views)."""
    rows = np.arange(height) * values.shape[0] // height
    columns = np.arange(width) * values.shape[1] // width
    return values[rows[:, None], columns[None, :]]
