"""A random input batch in the model's contract, for smoke tests, benchmarks and shape checks."""

from __future__ import annotations

import torch


def random_batch(
    batch_size: int,
    height: int,
    width: int,
    num_channels: int = 10,
    max_disparity: float = 40.0,
    valid_fraction: float = 1.0,
    seed: int = 0,
    device: torch.device | str | None = None,
) -> dict[str, torch.Tensor]:
    """Sparse random MES pairs, motion maps and ground truth of ``batch_size`` x ``height`` x ``width``.

    Returns ``left_mes`` / ``right_mes`` (B, L, H, W) with a polarity of +-1 at 30 % of the entries
    and 0 elsewhere, ``left_motion`` / ``right_motion`` (B, 1, H, W) uniform in [0, 1), ``disparity``
    (B, 1, H, W) uniform in [1, 1 + max_disparity) and ``valid`` (B, 1, H, W) bool, true at about
    ``valid_fraction`` of the pixels. The same seed gives the same batch.
    """
    generator = torch.Generator().manual_seed(seed)
    shape = (batch_size, num_channels, height, width)
    single = (batch_size, 1, height, width)

    def mes() -> torch.Tensor:
        sign = torch.randint(0, 2, shape, generator=generator).float() * 2 - 1
        return sign * (torch.rand(shape, generator=generator) < 0.3)

    batch = {
        "left_mes": mes(),
        "right_mes": mes(),
        "left_motion": torch.rand(single, generator=generator),
        "right_motion": torch.rand(single, generator=generator),
        "disparity": torch.rand(single, generator=generator) * max_disparity + 1,
        "valid": torch.rand(single, generator=generator) < valid_fraction,
    }
    return {key: value.to(device) for key, value in batch.items()} if device is not None else batch
