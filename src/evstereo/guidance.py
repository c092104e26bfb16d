"""Hint sources that need the proxy matcher: the rig's own confident matches, and the training mix.

* :class:`ProxyHints` (``--hints proxy``): the proxy labels (:mod:`evstereo.proxy`) of the frame's
  own event windows, with their confidence; no ground truth, so a result with them is
  *self-guided*.
* :class:`TrainingHints`: what a training sample is given (``data.hints``): nothing, a simulated
  LiDAR drawn from the ground truth (:class:`~evstereo.data.hints.SimulatedLidar`), or the proxy
  labels of its frame, so that one network learns to use hints, to doubt them as much as they
  deserve, and to do without them.
* :func:`hint_source_from_spec`: the source a command line names (``none``, ``proxy``,
  ``gt:DENSITY[:NOISE]``), and :func:`dataset_hint_source` the same or a folder of hint files
  (:mod:`evstereo.data.hint_files`) for a data set.

A source is called as ``source(request, generator)`` with a
:class:`~evstereo.data.hints.HintRequest` and returns :class:`~evstereo.data.hints.HintMaps`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from evstereo.config import quoted
from evstereo.data.config import HintConfig
from evstereo.data.hint_files import HintFolder, HintFrame
from evstereo.data.hints import (
    HintError,
    HintMaps,
    HintRequest,
    SimulatedLidar,
    draw_lidar_settings,
    lidar_hints,
    sample_rng,
)
from evstereo.events import event_count_images
from evstereo.proxy import ProxyParams, proxy_labels

logger = logging.getLogger(__name__)


def proxy_hints(request: HintRequest, max_disparity: int, params: ProxyParams | None = None) -> HintMaps:
    """The proxy labels of the frame's own windows as hints (their confidence as the hints'), with
    the matcher's default settings unless ``params`` are given."""
    left, right = request.windows()
    counts = [event_count_images(events, request.height, request.width) for events in (left, right)]
    labels = proxy_labels(*counts, max_disparity, params or ProxyParams())
    return HintMaps.from_sparse(labels.disparity, labels.confidence)


@dataclass(frozen=True)
class ProxyHints:
    """The self-guided source: :func:`proxy_hints` of every frame, with ``max_disparity`` the
    model's range; frames in ``stored`` (:func:`precompute_proxies`) are not matched again."""

    max_disparity: int
    params: ProxyParams = ProxyParams()
    stored: dict = field(default_factory=dict)

    def __call__(self, request: HintRequest, generator: torch.Generator | None = None) -> HintMaps:
        known = self.stored.get(frame_key(request))
        if known is not None:
            return known.maps()
        return proxy_hints(request, self.max_disparity, self.params)

    def describe(self) -> str:
        return "proxy (the proxy labels of the frame's own events; no ground truth)"


@dataclass(frozen=True)
class SparseHints:
    """Hints stored by their flat pixel indices (a tenth of the bytes of two maps at 10 % density),
    so that a data set can carry the proxies of all its frames to its loader workers."""

    height: int
    width: int
    index: np.ndarray
    disparity: np.ndarray
    confidence: np.ndarray

    @classmethod
    def of(cls, hints: HintMaps) -> SparseHints:
        index = np.flatnonzero(hints.confidence > 0).astype(np.int32)
        height, width = hints.confidence.shape
        return cls(
            height, width, index, hints.disparity.reshape(-1)[index], hints.confidence.reshape(-1)[index]
        )

    def maps(self) -> HintMaps:
        hints = HintMaps.empty(self.height, self.width)
        hints.disparity.reshape(-1)[self.index] = self.disparity
        hints.confidence.reshape(-1)[self.index] = self.confidence
        return hints


def frame_key(request: HintRequest) -> tuple[str, int]:
    """The key of a frame's stored hints: its sequence and its time."""
    return request.sequence, int(request.timestamp_us)


@dataclass
class TrainingHints:
    """The hints of training samples, drawn per sample from ``config`` (:class:`HintConfig`).

    With probability ``config.probability`` a sample gets hints: with ``config.proxy_share`` the
    proxy labels of its frame (looked up in ``proxies``, keyed by :func:`frame_key`; computed when
    absent), else a simulated LiDAR whose density, noise and outlier share are drawn per sample.
    Samples outside training (no generator) get the same draw every time (fixed by ``seed`` and
    the frame).
    """

    config: HintConfig
    max_disparity: int
    seed: int = 0
    proxies: dict[tuple[str, int], SparseHints] = field(default_factory=dict)
    params: ProxyParams = ProxyParams()

    def __call__(self, request: HintRequest, generator: torch.Generator | None = None) -> HintMaps:
        rng = sample_rng(generator, self.seed, request)
        if rng.random() >= self.config.probability:
            return HintMaps.empty(request.height, request.width)
        if rng.random() < self.config.proxy_share:
            stored = self.proxies.get(frame_key(request))
            return (
                stored.maps() if stored is not None else proxy_hints(request, self.max_disparity, self.params)
            )
        if request.ground_truth is None:
            return HintMaps.empty(request.height, request.width)
        density, noise, outliers = draw_lidar_settings(self.config, rng)
        return lidar_hints(request, density, noise, outliers, self.max_disparity, rng)

    def describe(self) -> str:
        c = self.config
        return (
            f"training hints: {100 * c.probability:g} % of the samples, {100 * c.proxy_share:g} % of those "
            f"the proxies, the rest a simulated LiDAR of density {c.density[0]:g}-{c.density[1]:g}, noise "
            f"<= {c.noise_px:g} px, outliers <= {100 * c.outliers:g} %"
        )


def precompute_proxies(
    requests: Iterable[HintRequest],
    max_disparity: int,
    params: ProxyParams | None = None,
    threads: int = 1,
    progress: bool = False,
) -> dict[tuple[str, int], SparseHints]:
    """The proxy hints of every frame of ``requests``, keyed by :func:`frame_key`: the windows are
    read in this thread, the matcher runs on ``threads`` threads (its numpy and OpenCV work
    releases the GIL)."""
    requests = list(requests)
    params = params or ProxyParams()

    def match(request: HintRequest, counts: list[np.ndarray]) -> SparseHints:
        labels = proxy_labels(*counts, max_disparity, params)
        return SparseHints.of(HintMaps.from_sparse(labels.disparity, labels.confidence))

    stored = {}
    with (
        ThreadPoolExecutor(max(1, int(threads))) as pool,
        tqdm(total=len(requests), desc="proxy hints", unit="frame", disable=not progress) as bar,
    ):
        pending = []
        for request in requests:
            left, right = request.windows()
            counts = [event_count_images(e, request.height, request.width) for e in (left, right)]
            pending.append((frame_key(request), pool.submit(match, request, counts)))
            if len(pending) > 4 * max(1, int(threads)):
                key, future = pending.pop(0)
                stored[key] = future.result()
                bar.update(1)
        for key, future in pending:
            stored[key] = future.result()
            bar.update(1)
    if stored:
        density = float(np.mean([s.index.size / (s.height * s.width) for s in stored.values()]))
        logger.info("proxy hints of %d frames: %.1f %% of the pixels", len(stored), 100 * density)
    return stored


#: What ``--hints`` accepts besides a folder (see :mod:`evstereo.hint_files`).
HINT_SPECS = ("none", "proxy", "gt:DENSITY[:NOISE]")


def hint_source_from_spec(spec: str, max_disparity: int, seed: int = 0):
    """The source ``spec`` names: ``none`` (None), ``proxy`` (:class:`ProxyHints`) or
    ``gt:DENSITY[:NOISE]`` (:class:`SimulatedLidar` with density a share in (0, 1] and noise in
    pixels, default 0.5; it uses the ground truth).

    Raises:
        HintError: any other spec, or numbers out of range, naming it.
    """
    if spec == "none":
        return None
    if spec == "proxy":
        return ProxyHints(int(max_disparity))
    if spec.startswith("gt:"):
        parts = spec[3:].split(":")
        try:
            density = float(parts[0])
            noise = float(parts[1]) if len(parts) > 1 else 0.5
        except ValueError:
            raise HintError(f"--hints {spec}: expected gt:DENSITY[:NOISE] with numbers") from None
        if len(parts) > 2 or not 0 < density <= 1 or not 0 <= noise <= 100:
            raise HintError(
                f"--hints {spec}: expected gt:DENSITY[:NOISE] with DENSITY in (0, 1] and NOISE in [0, 100] px"
            )
        return SimulatedLidar(density, noise, 0.0, float(max_disparity), seed)
    raise HintError(
        f"--hints {quoted(spec)}: expected one of {', '.join(HINT_SPECS)} or a folder of hint files"
    )


def dataset_hint_source(spec: str | None, dataset, max_disparity: int, seed: int = 0):
    """The hint source ``spec`` names for the frames of ``dataset`` (a
    :class:`~evstereo.data.DsecStereo`): as :func:`hint_source_from_spec`, or a folder of hint
    files with one subfolder per sequence (:class:`~evstereo.data.hint_files.HintFolder`, read and
    checked now). ``gt:`` needs the data set's ground truth.

    Raises:
        HintError: a spec that is none of these, a ``gt:`` spec on a split without ground truth, or
            a hint file that does not fit (naming it).
    """
    if spec is None or spec == "none":
        return None
    if spec == "proxy" or spec.startswith("gt:"):
        if spec.startswith("gt:") and not dataset.has_ground_truth:
            raise HintError(
                f"--hints {spec}: simulated LiDAR hints need ground truth; split {dataset.split!r} has none"
            )
        return hint_source_from_spec(spec, max_disparity, seed)
    if not os.path.isdir(spec):
        raise HintError(
            f"--hints {quoted(spec)}: expected one of {', '.join(HINT_SPECS)} or a folder of hint files"
        )
    frames = [
        HintFrame(s.name, int(t), int(i))
        for s in dataset.sequences
        for t, i in zip(s.timestamps, s.file_indices)
    ]
    return HintFolder(spec, frames, dataset.height, dataset.width, max_disparity)
