"""Augmentation and padding of one stereo frame, applied to its (H, W) maps before the MES is expanded.

A frame here is a dict of 2-D arrays of the same size: ``left_code``, ``right_code`` (int8 MES
codes), ``left_motion``, ``right_motion`` (float32) and, with ground truth, ``disparity`` (float32,
pixels, 0 = invalid). Both views always get the same crop window and the same flip, so rectified
rows stay aligned and the disparity of a pixel keeps its value:

* random crop: a window of the same rows and columns in both views;
* vertical flip: rows reversed in both views (a rectified pair stays rectified);
* never a horizontal flip: it would swap which view is left and turn disparities negative.

Random draws come from ``torch``: the default generator unless one is given. PyTorch seeds the
default generator differently in every DataLoader worker and every epoch, so augmentation differs
across workers with no worker-init function; :class:`~evstereo.data.dataset.DsecStereo` can also
give every sample its own generator, seeded from (seed, epoch, index), for exact resumes.
"""

from __future__ import annotations

import numpy as np
import torch

from evstereo.data.errors import DatasetError
from evstereo.padding import Padding, apply_padding, padding_for

Frame = dict[str, np.ndarray]


def frame_size(frame: Frame) -> tuple[int, int]:
    """(H, W) of a frame's maps (all must agree)."""
    sizes = {array.shape for array in frame.values()}
    if len(sizes) != 1:
        raise DatasetError(f"the maps of a frame differ in size: {sorted(sizes)}")
    height, width = sizes.pop()
    return height, width


def random_crop_origin(
    height: int, width: int, crop_height: int, crop_width: int, generator: torch.Generator | None = None
) -> tuple[int, int]:
    """A uniformly random (top, left) for a ``crop_height x crop_width`` window inside ``height x width``."""
    if crop_height > height or crop_width > width:
        raise DatasetError(f"crop {crop_height}x{crop_width} is larger than the {height}x{width} frame")
    top = int(torch.randint(0, height - crop_height + 1, (1,), generator=generator))
    left = int(torch.randint(0, width - crop_width + 1, (1,), generator=generator))
    return top, left


def crop(frame: Frame, top: int, left: int, height: int, width: int) -> Frame:
    """The same window ``[top:top+height, left:left+width]`` of every map (views)."""
    return {key: array[top : top + height, left : left + width] for key, array in frame.items()}


def vertical_flip(frame: Frame) -> Frame:
    """Every map upside down (views)."""
    return {key: array[::-1] for key, array in frame.items()}


def augment(
    frame: Frame,
    crop_size: tuple[int, int] | None,
    vflip_probability: float,
    generator: torch.Generator | None = None,
) -> Frame:
    """Training augmentation: a random crop of ``crop_size`` (if given), then a vertical flip."""
    if crop_size is not None:
        height, width = frame_size(frame)
        top, left = random_crop_origin(height, width, crop_size[0], crop_size[1], generator)
        frame = crop(frame, top, left, crop_size[0], crop_size[1])
    if float(torch.rand((), generator=generator)) < vflip_probability:
        frame = vertical_flip(frame)
    return frame


def pad_frame(frame: Frame, multiple: int) -> tuple[dict[str, torch.Tensor], Padding]:
    """Every map as a tensor padded at the bottom and right to multiples of ``multiple`` with zeros
    (no events, no ground truth), and the :class:`~evstereo.padding.Padding` to crop back with."""
    height, width = frame_size(frame)
    padding = padding_for(height, width, multiple)
    tensors = {
        key: apply_padding(torch.from_numpy(np.ascontiguousarray(array)), padding)
        for key, array in frame.items()
    }
    return tensors, padding
