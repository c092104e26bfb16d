"""Disparity error metrics: MAE, RMSE, 1PE, 2PE (paper Eq. 24-25), pooled and per image.

Each evaluated image gives an :class:`ImageErrors` (sums over its valid pixels). A split's figures
are then summarized two ways, both reported and labelled:

* ``pooled``: over all valid pixels of all images together (how the paper and DSEC report them);
* ``per_image_mean``: the mean over images of each image's own figure (what the Concentration Net
  code prints); images without a valid pixel are left out of this mean.

nPE is the percentage of valid pixels whose absolute error is greater than n pixels. An empty set
(no valid pixel) has ``num_pixels = 0`` and every metric ``nan``.

A prediction that is NaN or infinite at an evaluated pixel is an error, never a pass: it counts
above every nPE threshold and makes MAE and RMSE infinite; ``non_finite`` says how many there were.
(JSON writers of the package turn the infinities into ``null``.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass

import torch


@dataclass(frozen=True)
class ImageErrors:
    """Error sums of one image over the pixels that have ground truth and an estimate.

    ``num_pixels`` counts those pixels, ``num_ground_truth`` the pixels with ground truth; they differ
    only for sparse methods (density = num_pixels / num_ground_truth).
    """

    sequence: str
    timestamp_us: int
    num_pixels: int
    sum_abs: float
    sum_sq: float
    over_1px: int
    over_2px: int
    num_ground_truth: int
    non_finite: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class DisparityErrors:
    """MAE and RMSE in pixels, 1PE and 2PE in percent, over ``num_pixels`` pixels of ``num_images``;
    ``non_finite`` of those pixels had a NaN or infinite prediction (then MAE and RMSE are infinite)."""

    mae: float
    rmse: float
    pe1: float
    pe2: float
    num_pixels: int
    num_images: int
    density: float
    non_finite: int = 0

    def as_dict(self) -> dict:
        return {
            "mae": self.mae,
            "rmse": self.rmse,
            "1pe": self.pe1,
            "2pe": self.pe2,
            "num_pixels": self.num_pixels,
            "num_images": self.num_images,
            "density": self.density,
            "non_finite": self.non_finite,
        }

    def __getitem__(self, name: str) -> float:
        return self.as_dict()[name]


def image_errors(
    prediction: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    sequence: str = "",
    timestamp_us: int = 0,
    predicted: torch.Tensor | None = None,
) -> ImageErrors:
    """Error sums of one image.

    Args:
        prediction, target: (H, W) or (1, H, W) disparity in pixels.
        valid: bool, same shape: pixels with ground truth.
        predicted: optional bool mask of pixels where the method gave an estimate (sparse methods
            such as SGBM); errors are then taken over ``valid & predicted`` and the density is
            ``|valid & predicted| / |valid|``.

    A NaN or infinite prediction at an evaluated pixel counts in ``non_finite`` and as over 1 and
    2 px; ``sum_abs`` and ``sum_sq`` hold the finite errors only.
    """
    prediction = prediction.detach().reshape(target.shape).double()
    target = target.detach().double()
    valid = valid.detach().bool().reshape(target.shape)
    evaluated = valid if predicted is None else valid & predicted.bool().reshape(target.shape)
    error = (prediction - target).abs()[evaluated]
    finite = torch.isfinite(error)
    non_finite = int((~finite).sum())
    error = error[finite]
    return ImageErrors(
        sequence=sequence,
        timestamp_us=int(timestamp_us),
        num_pixels=int(finite.numel()),
        sum_abs=float(error.sum()),
        sum_sq=float((error * error).sum()),
        over_1px=int((error > 1).sum()) + non_finite,
        over_2px=int((error > 2).sum()) + non_finite,
        num_ground_truth=int(valid.sum()),
        non_finite=non_finite,
    )


def _pooled(images: list[ImageErrors]) -> DisparityErrors:
    n = sum(i.num_pixels for i in images)
    density = _density(images)
    if n == 0:
        return DisparityErrors(math.nan, math.nan, math.nan, math.nan, 0, len(images), density)
    non_finite = sum(i.non_finite for i in images)
    return DisparityErrors(
        mae=math.inf if non_finite else sum(i.sum_abs for i in images) / n,
        rmse=math.inf if non_finite else math.sqrt(sum(i.sum_sq for i in images) / n),
        pe1=100.0 * sum(i.over_1px for i in images) / n,
        pe2=100.0 * sum(i.over_2px for i in images) / n,
        num_pixels=n,
        num_images=len(images),
        density=density,
        non_finite=non_finite,
    )


def _density(images: list[ImageErrors]) -> float:
    """Fraction of ground-truth pixels that received an estimate; nan without ground truth."""
    with_gt = sum(i.num_ground_truth for i in images)
    return sum(i.num_pixels for i in images) / with_gt if with_gt else math.nan


def _per_image_mean(images: list[ImageErrors]) -> DisparityErrors:
    singles = [_pooled([i]) for i in images if i.num_pixels > 0]
    if not singles:
        return DisparityErrors(math.nan, math.nan, math.nan, math.nan, 0, 0, _density(images))

    def mean(values: Iterable[float]) -> float:
        values = list(values)
        return sum(values) / len(values)

    return DisparityErrors(
        mae=mean(s.mae for s in singles),
        rmse=mean(s.rmse for s in singles),
        pe1=mean(s.pe1 for s in singles),
        pe2=mean(s.pe2 for s in singles),
        num_pixels=sum(s.num_pixels for s in singles),
        num_images=len(singles),
        density=_density(images),
        non_finite=sum(s.non_finite for s in singles),
    )


def summarize(images: list[ImageErrors]) -> dict[str, DisparityErrors]:
    """``{"pooled": ..., "per_image_mean": ...}`` for a set of images."""
    return {"pooled": _pooled(images), "per_image_mean": _per_image_mean(images)}


class MetricsTable:
    """Collects :class:`ImageErrors` and summarizes them by any grouping of sequence names.

    >>> target, valid = torch.full((2, 3), 4.0), torch.ones(2, 3, dtype=torch.bool)
    >>> table = MetricsTable()
    >>> table.add(image_errors(target + 1, target, valid, "thun_01_a", 0))
    >>> table.add(image_errors(target, target, valid, "zurich_city_01_a", 100_000))
    >>> {city: s["pooled"].mae for city, s in table.grouped(lambda name: name.split("_")[0]).items()}
    {'thun': 1.0, 'zurich': 0.0}
    """

    def __init__(self) -> None:
        self.images: list[ImageErrors] = []

    def add(self, errors: ImageErrors) -> None:
        self.images.append(errors)

    def extend(self, errors: Iterable[ImageErrors]) -> None:
        self.images.extend(errors)

    def overall(self) -> dict[str, DisparityErrors]:
        return summarize(self.images)

    def grouped(self, key: Callable[[str], str | None]) -> dict[str, dict[str, DisparityErrors]]:
        """Summaries per group; ``key(sequence)`` names the group, None leaves the image out."""
        groups: dict[str, list[ImageErrors]] = {}
        for image in self.images:
            name = key(image.sequence)
            if name is not None:
                groups.setdefault(name, []).append(image)
        return {name: summarize(images) for name, images in sorted(groups.items())}

    def subset(self, sequences: Iterable[str]) -> MetricsTable:
        wanted = set(sequences)
        table = MetricsTable()
        table.extend(i for i in self.images if i.sequence in wanted)
        return table
