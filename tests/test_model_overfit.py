"""The small model learns stereo matching: a few dozen steps on one synthetic pair cut the loss >= 5x."""

from __future__ import annotations

import pytest
import torch

from evstereo.losses import LossConfig, compute_loss
from evstereo.models import create_model


def shifted_event_pair(height=48, width=96, channels=10, seed=0):
    """A random sparse MES seen by two cameras: background at 8 px, a box in front at 16 px.

    Channel ``l`` keeps a thinner random subset of the events, as the newest ``N / 2^l`` events
    would; the right view is the left one forward-warped by the disparity (nearer surface drawn last).
    """
    gen = torch.Generator().manual_seed(seed)
    disparity = torch.full((height, width), 8.0)
    disparity[12:36, 30:60] = 16.0
    polarity = torch.randint(0, 2, (channels, height, width), generator=gen).float() * 2 - 1
    density = 0.4 * 0.7 ** torch.arange(channels, dtype=torch.float32)
    left = polarity * (torch.rand(channels, height, width, generator=gen) < density.view(-1, 1, 1))
    right = torch.zeros_like(left)
    for value in (8.0, 16.0):
        rows, columns = (disparity == value).nonzero(as_tuple=True)
        target = columns - int(value)
        inside = target >= 0
        right[:, rows[inside], target[inside]] = left[:, rows[inside], columns[inside]]

    def motion(mes):
        return (mes != 0).any(0, keepdim=True).float() * torch.rand(1, height, width, generator=gen)

    valid = torch.arange(width).view(1, -1) >= disparity
    return {
        "left_mes": left[None],
        "right_mes": right[None],
        "left_motion": motion(left)[None],
        "right_motion": motion(right)[None],
        "disparity": disparity[None, None],
        "valid": valid[None, None],
    }


@pytest.mark.slow
def test_small_model_overfits_one_stereo_pair():
    torch.manual_seed(0)
    batch = shifted_event_pair()
    model = create_model("small").train()
    optimizer = torch.optim.Adam(model.parameters(), lr=2e-3)
    config = LossConfig()
    losses = []
    for _ in range(40):
        total, parts = compute_loss(model(batch), batch, config, model.config.max_disparity)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        losses.append(total.item())
    assert losses[-1] <= losses[0] / 5, losses
    # The full-resolution prediction itself matches to well under a pixel (smooth-L1 ~ error^2 / 2).
    assert parts["disparity_full"] < 0.5, parts
