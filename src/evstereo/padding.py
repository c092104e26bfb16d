"""The one padding helper: pad image tensors to a multiple of the network's stride, crop back.

Padding is added at the bottom and on the right with zeros (no events, no ground truth), so
cropping back is ``x[..., :height, :width]`` and pixel coordinates never move.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class Padding:
    """How a tensor was padded: original ``height, width`` and rows / columns added."""

    height: int
    width: int
    bottom: int
    right: int

    @property
    def is_identity(self) -> bool:
        return self.bottom == 0 and self.right == 0

    def as_tensor(self) -> torch.Tensor:
        """int64 (4,) ``[height, width, bottom, right]``, the form carried in a sample dict."""
        return torch.tensor([self.height, self.width, self.bottom, self.right], dtype=torch.int64)

    @classmethod
    def from_tensor(cls, values: torch.Tensor) -> Padding:
        """Inverse of :meth:`as_tensor`; for a batch (B, 4) all rows must be equal."""
        values = values.reshape(-1, 4)
        if not bool((values == values[0]).all()):
            raise ValueError("samples of one batch were padded differently")
        height, width, bottom, right = (int(v) for v in values[0])
        return cls(height, width, bottom, right)


def padding_for(height: int, width: int, multiple: int) -> Padding:
    """The :class:`Padding` that brings ``height x width`` up to multiples of ``multiple``."""
    if multiple < 1:
        raise ValueError(f"multiple must be >= 1, got {multiple}")
    return Padding(height, width, (-height) % multiple, (-width) % multiple)


def apply_padding(x: torch.Tensor, padding: Padding, value: float = 0.0) -> torch.Tensor:
    """Pad (..., H, W) as ``padding`` says (H, W must be its original size)."""
    if tuple(x.shape[-2:]) != (padding.height, padding.width):
        raise ValueError(
            f"tensor is {tuple(x.shape[-2:])}, padding was computed for {(padding.height, padding.width)}"
        )
    if padding.is_identity:
        return x
    if x.dtype == torch.bool:
        return F.pad(x.to(torch.uint8), (0, padding.right, 0, padding.bottom), value=int(value)).bool()
    return F.pad(x, (0, padding.right, 0, padding.bottom), value=value)


def unpad(x: torch.Tensor, padding: Padding) -> torch.Tensor:
    """Crop (..., H', W') back to the original (..., H, W)."""
    return x[..., : padding.height, : padding.width]
