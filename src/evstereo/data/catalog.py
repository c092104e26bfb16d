"""From a root and a split name to opened, validated sequences (shared by the data set and the cache).

The benchmark of the root (DSEC, MVSEC, M3ED: :mod:`evstereo.data.datasets`) names the split's
sequences and opens them; what is shared here is skipping bad sequences and the split's checks.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

from evstereo.data.benchmark import LabelledSequence
from evstereo.data.config import DataConfig
from evstereo.data.datasets import resolve_benchmark
from evstereo.data.dsec import sequence_names, split_sequence_names
from evstereo.data.errors import DatasetError, SequenceError, SkippedSequenceWarning

__all__ = ["OpenedSplit", "open_split", "sequence_names", "split_sequence_names"]


@dataclass
class OpenedSplit:
    """The sequences of one split, and the bad ones skipped (name -> reason)."""

    split: str
    sequences: list[LabelledSequence]
    skipped: dict[str, str] = field(default_factory=dict)

    def skip_summary(self) -> str:
        """One line naming the skipped sequences, or ``""``."""
        if not self.skipped:
            return ""
        total = len(self.sequences) + len(self.skipped)
        return f"split {self.split!r}: skipped {len(self.skipped)} of {total} sequences: {', '.join(self.skipped)}"


def open_split(config: DataConfig, split: str) -> OpenedSplit:
    """Open and validate every sequence of ``split``.

    With ``config.skip_bad_sequences`` a bad sequence is skipped with one
    :class:`~evstereo.data.errors.SkippedSequenceWarning`, and one more warning sums them up;
    without it the first bad sequence raises its :class:`~evstereo.data.errors.SequenceError`.

    Raises:
        DatasetError: also when every sequence was skipped, when the sequences differ in frame size,
            or when some have ground truth and others not.
    """
    benchmark = resolve_benchmark(config)
    root, split_dir, names = benchmark.split_sequence_names(config, split)
    opened = OpenedSplit(split, [])
    for name in names:
        try:
            opened.sequences.append(benchmark.open_sequence(root, split_dir, name))
        except SequenceError as exc:
            if not config.skip_bad_sequences:
                raise
            opened.skipped[name] = str(exc)
            warnings.warn(f"skipping bad sequence: {exc}", SkippedSequenceWarning, stacklevel=2)
    if opened.skipped:
        warnings.warn(opened.skip_summary(), SkippedSequenceWarning, stacklevel=2)
    if not opened.sequences:
        raise DatasetError(
            f"split {split!r}: every sequence was skipped as bad ({', '.join(opened.skipped)})"
        )
    _check_consistent(opened.sequences, split)
    return opened


def _check_consistent(sequences: list[LabelledSequence], split: str) -> None:
    first = sequences[0]
    for sequence in sequences[1:]:
        if (sequence.height, sequence.width) != (first.height, first.width):
            raise DatasetError(
                f"split {split!r}: sequence {sequence.name!r} is {sequence.height}x{sequence.width} but "
                f"{first.name!r} is {first.height}x{first.width}; a split must have one frame size"
            )
    with_gt = [s.name for s in sequences if s.has_ground_truth]
    if with_gt and len(with_gt) != len(sequences):
        without = [s.name for s in sequences if not s.has_ground_truth]
        raise DatasetError(
            f"split {split!r}: sequences {with_gt} have ground truth but {without} do not; "
            "restrict the split with data.sequences"
        )
