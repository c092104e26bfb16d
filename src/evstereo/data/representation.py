"""The representations of one stereo frame in compact form, and their expansion into network input.

The MES of a pixel is fully determined by the polarity of its newest event and by how many of the
nested windows contain that event: channel ``l`` covers the newest ``n >> l`` events, so if the
pixel's newest event lies in the newest ``n >> k`` events but not in the newest ``n >> (k+1)``,
channels ``0..k`` hold its polarity and the others 0. One int8 per pixel, the **MES code**, stores
it: ``code = +-(number of channels holding the pixel's polarity)``, signed by that polarity, 0 for a
pixel without events. Augmentation crops and flips the codes (10x smaller than the stack) and the
stack is expanded only at the end, by :func:`decode_mes`; the cache stores the codes too.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numba
import numpy as np
import torch

from evstereo.data.config import RepresentationConfig
from evstereo.data.layout import CAMERAS
from evstereo.events import Events, mes_and_motion


@dataclass(frozen=True)
class FrameRepresentation:
    """Left and right representations of one frame, before augmentation.

    Attributes:
        left_code, right_code: int8 (H, W) MES codes (see the module docstring).
        left_motion, right_motion: float32 (H, W) motion confidence maps.
        left_events, right_events: how many events each window held (after clipping and
            rectification).
    """

    left_code: np.ndarray
    right_code: np.ndarray
    left_motion: np.ndarray
    right_motion: np.ndarray
    left_events: int
    right_events: int

    def maps(self) -> dict[str, np.ndarray]:
        """The four maps by name: ``left_code``, ``right_code``, ``left_motion``, ``right_motion``."""
        return {
            "left_code": self.left_code,
            "right_code": self.right_code,
            "left_motion": self.left_motion,
            "right_motion": self.right_motion,
        }


def camera_representation(
    events: Events, height: int, width: int, config: RepresentationConfig
) -> tuple[np.ndarray, np.ndarray]:
    """MES code int8 (H, W) and motion map float32 (H, W) of one camera's rectified window."""
    mes, motion = mes_and_motion(events, height, width, config.num_channels, None, config.tau_us)
    return encode_mes(mes), motion[0]


def network_tensors(maps: Mapping, num_channels: int) -> dict[str, torch.Tensor]:
    """The network's input tensors of one frame from its MES codes and motion maps.

    Args:
        maps: ``left_code``, ``right_code`` int8 (H, W) and ``left_motion``, ``right_motion``
            float32 (H, W), numpy arrays or CPU tensors (other keys are ignored).
        num_channels: L.

    Returns:
        ``left_mes``, ``right_mes`` float32 (L, H, W) and ``left_motion``, ``right_motion`` float32
        (1, H, W), on the CPU.
    """
    tensors = {}
    for side in CAMERAS:
        code = np.asarray(maps[f"{side}_code"])
        tensors[f"{side}_mes"] = torch.from_numpy(decode_mes(code, num_channels))
    for side in CAMERAS:
        tensors[f"{side}_motion"] = torch.as_tensor(maps[f"{side}_motion"]).unsqueeze(0)
    return tensors


def encode_mes(mes: np.ndarray) -> np.ndarray:
    """MES float32 (L, H, W) -> MES code int8 (H, W); L <= 127 and the channels nested as the MES is."""
    count = np.count_nonzero(mes, axis=0)
    return np.where(mes[0] < 0, -count, count).astype(np.int8)


def decode_mes(code: np.ndarray, num_channels: int) -> np.ndarray:
    """MES code int8 (H, W) -> MES float32 (L, H, W) with values in {-1, 0, +1}."""
    height, width = code.shape
    out = np.empty((num_channels, height * width), np.float32)
    _decode_into(np.ascontiguousarray(code).reshape(-1), out)
    return out.reshape(num_channels, height, width)


def expand_mes_codes(code: torch.Tensor, num_channels: int) -> torch.Tensor:
    """MES codes int8 (..., 1, H, W) -> MES float32 (..., L, H, W), on the codes' device.

    :func:`decode_mes` for a batch: on the CPU the same compiled loop, writing the output once; on
    other devices one element-wise torch expression (:func:`expand_mes_codes_torch`).
    """
    if code.device.type != "cpu":
        return expand_mes_codes_torch(code, num_channels)
    *batch, _, height, width = code.shape
    flat = code.detach().contiguous().reshape(-1, height * width).numpy()
    out = np.empty((flat.shape[0], num_channels, height * width), np.float32)
    for i in range(flat.shape[0]):
        _decode_into(flat[i], out[i])
    return torch.from_numpy(out).reshape(*batch, num_channels, height, width)


def expand_mes_codes_torch(code: torch.Tensor, num_channels: int) -> torch.Tensor:
    """The torch expression behind :func:`expand_mes_codes` for GPU tensors (any device)."""
    levels = torch.arange(num_channels, dtype=torch.int16, device=code.device).view(num_channels, 1, 1)
    code = code.to(torch.int16)
    return ((code.abs() > levels) * code.sign()).to(torch.float32)


@numba.njit(cache=True, nogil=True)
def _decode_into(code, out):
    num_channels, n = out.shape
    for level in range(num_channels):
        for j in range(n):
            c = code[j]
            if c > level:
                out[level, j] = 1.0
            elif -c > level:
                out[level, j] = -1.0
            else:
                out[level, j] = 0.0
