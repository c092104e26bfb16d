"""Disparity from an aggregated cost (similarity) volume: soft arg-max, local soft arg-max, winner-take-all.

Every estimator maps (B, D, H, W) similarities over the candidates ``0 .. D - 1`` to (B, 1, H, W)
float32 disparities in candidate units:

- ``soft`` (the paper's): the expectation under ``softmax`` over all candidates. Where the
  distribution has two modes (a pixel on a depth edge), it answers a value between them.
- ``local``: the expectation under ``softmax`` restricted to the ``2 r + 1`` candidates around the
  best one. It follows the strongest mode and ignores the others; differentiable in the window's
  similarities, so it is meant to be trained with, not only used at inference.
- ``wta``: the best candidate (no gradient, integer values).

They are computed in float32 whatever the volume's dtype: bfloat16 would round 150 px to a
multiple of 1 px.
"""

from __future__ import annotations

import functools

import torch

from evstereo.errors import InvalidArgumentError

#: Candidates either side of the best one that the local soft arg-max reads by default.
DEFAULT_LOCAL_RADIUS = 2


def _candidates(volume: torch.Tensor) -> torch.Tensor:
    return torch.arange(volume.shape[1], device=volume.device, dtype=torch.float32).view(1, -1, 1, 1)


def soft_argmax(volume: torch.Tensor) -> torch.Tensor:
    """Expected disparity under ``softmax`` over candidates: (B, D, H, W) -> (B, 1, H, W), in [0, D - 1]."""
    probabilities = volume.float().softmax(dim=1)
    return (probabilities * _candidates(volume)).sum(dim=1, keepdim=True)


def local_soft_argmax(volume: torch.Tensor, radius: int = DEFAULT_LOCAL_RADIUS) -> torch.Tensor:
    """Expected disparity under ``softmax`` over the candidates within ``radius`` of the best one.

    (B, D, H, W) -> (B, 1, H, W), in [0, D - 1]. With ``radius >= D - 1`` it equals :func:`soft_argmax`.
    """
    if radius < 0:
        raise ValueError(f"radius must be >= 0, got {radius}")
    volume = volume.float()
    candidates = _candidates(volume)
    best = volume.detach().argmax(dim=1, keepdim=True)
    outside = (candidates - best).abs() > radius
    probabilities = volume.masked_fill(outside, float("-inf")).softmax(dim=1)
    return (probabilities * candidates).sum(dim=1, keepdim=True)


def winner_take_all(volume: torch.Tensor) -> torch.Tensor:
    """Candidate of highest similarity: (B, D, H, W) -> (B, 1, H, W) float32 integers (no gradient)."""
    return volume.argmax(dim=1, keepdim=True).float()


#: The estimators by the names the model config and the commands use.
ESTIMATORS = ("soft", "local", "wta")


def estimator(name: str, local_radius: int = DEFAULT_LOCAL_RADIUS):
    """The estimator called ``name`` (one of :data:`ESTIMATORS`): a function (B, D, H, W) -> (B, 1, H, W)."""
    if name == "soft":
        return soft_argmax
    if name == "local":
        return functools.partial(local_soft_argmax, radius=local_radius)
    if name == "wta":
        return winner_take_all
    raise InvalidArgumentError(f"unknown disparity estimator {name!r}; known: {', '.join(ESTIMATORS)}")
