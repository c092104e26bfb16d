"""``DsecStereo``: the stereo samples of one split of a DSEC-layout root (real DSEC or synthetic).

A sample is a dict (tensors channel-first, one shape for every sample of a data set, so PyTorch's
default collation batches them):

=================  ==================  ================================================================
key                type                meaning
=================  ==================  ================================================================
``left_mes``       float32 (L, H, W)   mixed-density event stack of the left camera, values in {-1, 0, 1}
``right_mes``      float32 (L, H, W)   the same for the right camera
``left_motion``    float32 (1, H, W)   motion confidence map ``exp(-(t_max - t_last) / tau)``, 0 = no event
``right_motion``   float32 (1, H, W)   the same for the right camera
``disparity``      float32 (1, H, W)   ground-truth disparity of the left view, pixels; 0 = invalid
``valid``          bool (1, H, W)      ``disparity > 0``
``sequence``       str                 sequence name
``timestamp_us``   int                 the frame's timestamp, µs in the events' clock
``file_index``     int                 DSEC file index (name of the ground-truth / submission PNG)
``padding``        int64 (4,)          ``[height, width, bottom, right]``: the frame was ``height x width``
                                       before padding; crop back with :func:`evstereo.padding.unpad`
``hint_disparity`` float32 (1, H, W)   only with a :attr:`DsecStereo.hint_source`: sparse hinted disparity
``hint_confidence`` float32 (1, H, W)  and its confidence in [0, 1], 0 = no hint (:mod:`evstereo.data.hints`)
=================  ==================  ================================================================

With ``compact_mes=True`` the stacks travel as their MES codes instead (:mod:`evstereo.data.representation`):
``left_mes_code`` and ``right_mes_code``, int8 (1, H, W), 10x smaller than the stacks, so that
DataLoader workers move a tenth of the bytes; :func:`expand_mes_batch` turns a batch (best after
moving it to the GPU) into the keys above.

``disparity`` and ``valid`` are present exactly when the split has ground truth (every training
split; test splits of synthetic trees) — DSEC's test split has none, and then the keys are absent
(:attr:`DsecStereo.has_ground_truth` says which). ``H, W`` is the crop size in training with
``augment=True`` and the frame size otherwise, each padded to ``pad_multiple`` (when set); padded pixels hold no
events, no motion and no valid ground truth.

With ``data.density_jitter`` or ``data.event_dropout`` set, a training sample's window is scaled
and its events thinned first (:mod:`evstereo.data.density`), from the events even where a cache
holds the frame.

With a :attr:`DsecStereo.hint_source` set, every sample carries the hints the source gives its
frame (drawn with the sample's augmentation generator in training), cropped, flipped and padded
with the other maps.

Augmentation draws from torch's global generator (seeded per DataLoader worker by PyTorch), or,
once :attr:`DsecStereo.augmentation_seed` is set, from a generator seeded with (seed, epoch, sample
index), so that a sample's crop and flip depend on nothing else (:meth:`DsecStereo.set_epoch`): not
on the number of workers, the batch order or where a run was resumed.

The representation of a frame comes from the cache when ``cache_dir`` holds it (see
:mod:`evstereo.data.cache`) and is built from the event files otherwise; both give the same values.
Nothing is written while samples are read. Event files are opened lazily in each worker process.
"""

from __future__ import annotations

import bisect
import dataclasses
import logging
import os
import warnings

import numpy as np
import torch
from torch.utils.data import Dataset

from evstereo.config import from_dict
from evstereo.data.cache import RepresentationCache
from evstereo.data.catalog import open_split
from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.density import density_augmented_representation, draw_density
from evstereo.data.errors import DatasetError
from evstereo.data.hints import HintRequest
from evstereo.data.layout import CAMERAS
from evstereo.data.representation import FrameRepresentation, expand_mes_codes, network_tensors
from evstereo.data.transforms import augment, pad_frame
from evstereo.hint_keys import HINT_KEYS

logger = logging.getLogger(__name__)

_OPTIONS = tuple(f.name for f in dataclasses.fields(DataConfig) if f.name != "root")


class DsecStereo(Dataset):
    """Stereo samples of one split of a DSEC-layout root.

    Args:
        root: the DSEC-layout root (holding ``train/`` and ``test/``).
        split: a split name of :mod:`evstereo.data.splits` (``train``, ``test``, ``ablation_train``,
            ``ablation_val``, each optionally with ``_night``).
        augment: random crop and vertical flip (training); otherwise whole frames.
        compact_mes: give MES codes instead of stacks (see the module docstring).
        **options: any field of :class:`~evstereo.data.config.DataConfig` but ``root``
            (``representation`` may be a dict), e.g. ``crop=(96, 128)``, ``cache_dir="cache"``,
            ``skip_bad_sequences=True``.

    Attributes:
        config: the resolved :class:`DataConfig`.
        sequences: the opened :class:`~evstereo.data.sequence.DsecSequence` objects.
        skipped: bad sequences skipped (name -> reason), with ``skip_bad_sequences``.
        has_ground_truth: whether samples carry ``disparity`` and ``valid``.
        height, width: the frame size before cropping and padding.
        augmentation_seed: None (draw from torch's global generator) or a seed that, with the epoch
            and the sample index, fixes each sample's augmentation.
        epoch: the epoch given to :meth:`set_epoch`.
        hint_source: None (no hint keys) or a hint source (:mod:`evstereo.data.hints`) whose
            hints every sample carries.

    Raises:
        DatasetError / SequenceError: for a missing root, split or file, naming it.
    """

    def __init__(
        self, root: str | os.PathLike, split: str, augment: bool = False, compact_mes: bool = False, **options
    ):
        unknown = sorted(set(options) - set(_OPTIONS))
        if unknown:
            raise DatasetError(f"unknown DsecStereo option {unknown[0]!r}; options: {', '.join(_OPTIONS)}")
        if isinstance(options.get("representation"), dict):
            options["representation"] = from_dict(
                RepresentationConfig, options["representation"], "representation"
            )
        self.config = DataConfig(root=os.fspath(root), **options)
        self.split = split
        self.augment = bool(augment)
        self.compact_mes = bool(compact_mes)
        opened = open_split(self.config, split)
        self.sequences = opened.sequences
        self.skipped = opened.skipped
        self.height, self.width = self.sequences[0].height, self.sequences[0].width
        self.has_ground_truth = self.sequences[0].has_ground_truth
        crop = self.config.crop
        if self.augment and crop is not None and (crop[0] > self.height or crop[1] > self.width):
            raise DatasetError(
                f"data.crop {crop[0]}x{crop[1]} is larger than the {self.height}x{self.width} frames of {root}"
            )
        self.augmentation_seed: int | None = None
        self.epoch = 0
        self.hint_source = None
        self._ends = np.cumsum([len(s) for s in self.sequences]).tolist()
        self._cache, self._cached = self._open_cache()
        logger.info("%s", "; ".join(self.summary()))

    @classmethod
    def from_config(
        cls, config: DataConfig, split: str, augment: bool = False, compact_mes: bool = False
    ) -> DsecStereo:
        """The data set of ``split`` as ``config`` describes it."""
        options = {name: getattr(config, name) for name in _OPTIONS}
        return cls(config.root, split, augment, compact_mes, **options)

    def __len__(self) -> int:
        return self._ends[-1]

    def __repr__(self) -> str:
        return (
            f"DsecStereo({self.config.root!r}, split={self.split!r}, sequences={len(self.sequences)}, "
            f"frames={len(self)}, augment={self.augment})"
        )

    def set_epoch(self, epoch: int) -> None:
        """The epoch that, with :attr:`augmentation_seed`, seeds the augmentation; set it before
        creating the epoch's DataLoader (persistent workers keep the value they started with)."""
        self.epoch = int(epoch)

    def augmentation_generator(self, index: int) -> torch.Generator | None:
        """The generator sample ``index`` is augmented with (None: torch's global one)."""
        if self.augmentation_seed is None:
            return None
        entropy = [self.augmentation_seed, self.epoch, index]
        seed = np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0]
        return torch.Generator().manual_seed(int(seed))

    def locate(self, index: int) -> tuple[int, int]:
        """(sequence number, frame number within it) of sample ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range for {len(self)} samples")
        sequence = bisect.bisect_right(self._ends, index)
        start = self._ends[sequence - 1] if sequence else 0
        return sequence, index - start

    def frame_representation(self, index: int) -> FrameRepresentation:
        """The compact representation of sample ``index`` (from the cache when it holds it)."""
        number, frame = self.locate(index)
        sequence = self.sequences[number]
        if self._cache is not None and int(sequence.file_indices[frame]) in self._cached[number]:
            return self._cache.read(sequence, frame)
        return sequence.representation(frame, self.config.representation)

    def __getitem__(self, index: int) -> dict:
        number, frame = self.locate(index)
        sequence = self.sequences[number]
        generator = self.augmentation_generator(index) if self.augment else None
        if self.augment and self.config.jitters_density:
            draw = draw_density(self.config, generator)
            timestamp = int(sequence.timestamps[frame])
            representation = density_augmented_representation(
                sequence.source, timestamp, self.config.representation, draw
            )
        else:
            representation = self.frame_representation(index)
        maps = representation.maps()
        if self.has_ground_truth:
            maps["disparity"] = sequence.disparity(frame)
        if self.hint_source is not None:
            draws = generator if generator is not None or not self.augment else torch.default_generator
            maps |= self.hint_source(self.hint_request(index, maps.get("disparity")), draws).maps()
        if self.augment:
            maps = augment(maps, self.config.crop, self.config.vflip_probability, generator)
        tensors, padding = pad_frame(maps, self.config.pad_multiple or 1)
        if self.compact_mes:
            sample = {f"{side}_mes_code": tensors[f"{side}_code"].unsqueeze(0) for side in CAMERAS}
            sample |= {f"{side}_motion": tensors[f"{side}_motion"].unsqueeze(0) for side in CAMERAS}
        else:
            sample = network_tensors(tensors, self.config.representation.num_channels)
        if self.has_ground_truth:
            disparity = tensors["disparity"].unsqueeze(0)
            sample["disparity"] = disparity
            sample["valid"] = disparity > 0
        sample["sequence"] = sequence.name
        sample["timestamp_us"] = int(sequence.timestamps[frame])
        sample["file_index"] = int(sequence.file_indices[frame])
        sample["padding"] = padding.as_tensor()
        for key in HINT_KEYS:
            if key in tensors:
                sample[key] = tensors[key].unsqueeze(0)
        return sample

    def hint_request(self, index: int, ground_truth: np.ndarray | None = None) -> HintRequest:
        """What a hint source may read of sample ``index`` (its windows are read when asked for)."""
        number, frame = self.locate(index)
        sequence = self.sequences[number]
        timestamp = int(sequence.timestamps[frame])
        return HintRequest(
            sequence=sequence.name,
            frame=frame,
            timestamp_us=timestamp,
            file_index=int(sequence.file_indices[frame]),
            height=self.height,
            width=self.width,
            ground_truth=ground_truth,
            windows=lambda: sequence.source.windows(timestamp, self.config.representation),
        )

    @property
    def cached_frames(self) -> int:
        """How many samples are read from the cache."""
        return sum(len(c) for c in self._cached) if self._cache is not None else 0

    def summary(self) -> list[str]:
        """Lines saying what the data set holds, what was skipped and how much is cached."""
        without = sum(s.frames_without_events for s in self.sequences)
        action = "kept with empty windows" if self.sequences[0].split_dir == "test" else "skipped"
        lines = [
            f"split {self.split!r} of {self.config.root}: {len(self.sequences)} sequences, {len(self)} frames "
            f"of {self.height}x{self.width}, ground truth: {'yes' if self.has_ground_truth else 'no'}",
            f"frames with no events before them: {without} ({action})",
        ]
        if self._cache is not None:
            lines.append(f"cache {self._cache.directory}: {self.cached_frames} of {len(self)} frames")
        lines += [f"skipped bad sequence {name}: {reason}" for name, reason in self.skipped.items()]
        return lines

    def _open_cache(self) -> tuple[RepresentationCache | None, list[set[int]]]:
        if not self.config.cache_dir:
            return None, [set() for _ in self.sequences]
        cache = RepresentationCache(self.config.cache_dir, self.config.representation)
        if not cache.exists():
            logger.info("no cache at %s: building representations from the event files", cache.directory)
            return cache, [set() for _ in self.sequences]
        cached = []
        for sequence in self.sequences:
            indices = cache.cached_file_indices(sequence)
            if indices is None:
                warnings.warn(
                    f"the cache of sequence {sequence.name!r} in {cache.directory} was built from other input "
                    "files: building it from the event files (rerun evstereo preprocess)",
                    stacklevel=3,
                )
                indices = set()
            cached.append(indices)
        return cache, cached


def expand_mes_batch(batch: dict, num_channels: int) -> dict:
    """A batch of ``compact_mes`` samples with ``left_mes`` / ``right_mes`` float32 (B, L, H, W) in
    place of the codes, computed on the codes' device; the other keys are passed through."""
    expanded = {key: value for key, value in batch.items() if not key.endswith("_mes_code")}
    for side in CAMERAS:
        expanded[f"{side}_mes"] = expand_mes_codes(batch[f"{side}_mes_code"], num_channels)
    return expanded
