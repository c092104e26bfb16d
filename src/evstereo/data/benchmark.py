"""The data-set seam: what every benchmark module under ``data/`` gives the rest of the package.

A benchmark (DSEC, MVSEC, M3ED, ...) is one module that builds a :class:`StereoBenchmark` and one
line of :data:`evstereo.data.datasets.REGISTRY`. Everything above ``data/`` (the data set, the
cache, ``evaluate``, ``train``, ``adapt``, ``info``) asks the registry for the benchmark of a root
and then only uses this interface, never a layout:

* :attr:`~StereoBenchmark.detect`: whether a root is laid out as this benchmark (cheap: names only).
* :attr:`~StereoBenchmark.check_split`: refuses a split name it does not know (names only, no file).
* :attr:`~StereoBenchmark.split_sequence_names`: ``(root, split_dir, names)`` of a split.
* :attr:`~StereoBenchmark.open_sequence`: one validated sequence, an object with the attributes of
  :class:`LabelledSequence`.
* :attr:`~StereoBenchmark.open_recording`: a sequence's two cameras, rectified, as a
  :class:`~evstereo.data.source.StereoEventSource`, without opening any ground truth.

A sequence holds its frames with timestamps (µs, the events' clock), both cameras' events and their
rectification (its ``source``), ground truth as disparity in pixels with 0 where invalid, and the
focal length times baseline that turns disparity into depth (``focal_baseline``, pixel metres).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.representation import FrameRepresentation
from evstereo.data.source import StereoEventSource


class LabelledSequence(Protocol):
    """One sequence of a benchmark, validated when opened (every benchmark's sequence has these).

    Attributes:
        name, split_dir: the sequence and the folder (or role) it was found under.
        source: the two cameras' rectified events.
        height, width: the rectified frame size.
        timestamps: int64 (N,) frame times, µs, increasing.
        file_indices: int64 (N,) the frames' numbers in the benchmark's own naming.
        has_ground_truth: whether :meth:`disparity` can be called.
        frames_without_events: frames with no event before them.
        common_range: (first, last) µs that both cameras recorded.
        fingerprint: a digest of the inputs, to tell a cache built from other files.
        focal_baseline: f * b (pixel metres) of the rectified pair, or None where unknown.
    """

    name: str
    split_dir: str
    source: StereoEventSource
    height: int
    width: int
    timestamps: np.ndarray
    file_indices: np.ndarray
    frames_without_events: int
    common_range: tuple[int, int]
    fingerprint: dict

    @property
    def has_ground_truth(self) -> bool: ...

    @property
    def focal_baseline(self) -> float | None: ...

    def __len__(self) -> int: ...

    def disparity(self, index: int) -> np.ndarray:
        """float32 (H, W) ground-truth disparity of frame ``index``, pixels, 0 where invalid."""
        ...

    def representation(self, index: int, config: RepresentationConfig) -> FrameRepresentation: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class StereoBenchmark:
    """One benchmark's module behind the seam (see the module docstring).

    Attributes:
        name: the registry name (``dsec``, ``mvsec``, ``m3ed``), what ``data.dataset`` says.
        title: what reports call it.
        sensor_size: (H, W) of its event cameras.
        split_names: the split names it understands, for error messages and docs.
        detect, check_split, split_sequence_names, open_sequence, open_recording: see the module
            docstring.
        protocol: the name of the benchmark's own evaluation protocol printed beside ours
            (``"mvsec"``: Tulyakov et al.'s depth and disparity errors), or None.
    """

    name: str
    title: str
    sensor_size: tuple[int, int]
    split_names: tuple[str, ...]
    detect: Callable[[Path], bool]
    check_split: Callable[[str], object]
    split_sequence_names: Callable[[DataConfig, str], tuple[Path, str, list[str]]]
    open_sequence: Callable[[Path, str, str], LabelledSequence]
    open_recording: Callable[[Path, str, str], StereoEventSource]
    protocol: str | None = None
