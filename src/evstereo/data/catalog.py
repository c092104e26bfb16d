"""From a root and a split name to opened, validated sequences (shared by the data set and the cache)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

from evstereo.data.config import DataConfig
from evstereo.data.errors import DatasetError, SequenceError, SkippedSequenceWarning, UnknownFamilyWarning
from evstereo.data.sequence import DsecSequence
from evstereo.data.splits import (
    FAMILY_SEPARATOR,
    family_of,
    parse_split,
    select_sequences,
    split_directory,
    split_families,
)


@dataclass
class OpenedSplit:
    """The sequences of one split, and the bad ones skipped (name -> reason)."""

    split: str
    sequences: list[DsecSequence]
    skipped: dict[str, str] = field(default_factory=dict)

    def skip_summary(self) -> str:
        """One line naming the skipped sequences, or ``""``."""
        if not self.skipped:
            return ""
        total = len(self.sequences) + len(self.skipped)
        return f"split {self.split!r}: skipped {len(self.skipped)} of {total} sequences: {', '.join(self.skipped)}"


def sequence_names(root: Path, split_dir: str) -> list[str]:
    """The sequence folders under ``root/split_dir`` (sorted; hidden folders ignored)."""
    folder = root / split_dir
    if not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))


def split_sequence_names(config: DataConfig, split: str) -> tuple[Path, str, list[str]]:
    """``(root, split_dir, names)`` of ``split`` under ``config.root``, restricted to ``config.sequences``.

    Raises:
        DatasetError: no root, no split folder, a requested sequence missing or not in the split,
            or an empty split.
    """
    parse_split(split)
    if not config.root:
        raise DatasetError(
            "data.root is not set: give the DSEC-layout root (the folder holding train/ and test/)"
        )
    root = Path(config.root)
    split_dir = split_directory(split)
    folder = root / split_dir
    if not folder.is_dir():
        raise DatasetError(f"{folder}: folder not found (a DSEC-layout root holds train/ and test/)")
    found = sequence_names(root, split_dir)
    _check_filter_families(split, found, folder)
    names = select_sequences(
        split,
        found if split_dir == "train" else [],
        found if split_dir == "test" else [],
        config.ablation_seed,
        config.ablation_val_fraction,
        config.night_sequences,
    )
    if config.sequences:
        for name in config.sequences:
            if name not in found:
                raise DatasetError(f"{folder / name}: sequence folder not found")
            if name not in names:
                raise DatasetError(
                    f"sequence {name!r} is not in split {split!r} (which holds {', '.join(names)})"
                )
        names = [name for name in names if name in config.sequences]
    if not names:
        families = _families(found)
        detail = f"; families found: {', '.join(families)}" if families and FAMILY_SEPARATOR in split else ""
        raise DatasetError(
            f"split {split!r} of {root} holds no sequences (found under {folder}: {found}{detail})"
        )
    return root, split_dir, names


def _families(names: list[str]) -> list[str]:
    """The synthetic families of the sequences ``names``, sorted (none for DSEC's)."""
    return sorted({family for family in map(family_of, names) if family})


def _check_filter_families(split: str, found: list[str], folder: Path) -> None:
    """Refuse a family that ``split`` keeps but no sequence under ``folder`` is of (``test:indoor+kitchen``),
    and warn of one it excludes in vain (``train:-indor``: a typo would leave the held-out family in)."""
    kept, excluded = split_families(split)
    families = _families(found)
    listed = ", ".join(families) or "none: its sequences are not synthetic"
    missing = [name for name in kept or () if name not in families]
    if missing:
        raise DatasetError(
            f"split {split!r}: no sequence under {folder} is of family {', '.join(map(repr, missing))} "
            f"(families found: {listed})"
        )
    missing = [name for name in excluded if name not in families]
    if missing and families:
        warnings.warn(
            f"split {split!r}: no sequence under {folder} is of family {', '.join(map(repr, missing))}, so "
            f"nothing is left out for it (families found: {listed})",
            UnknownFamilyWarning,
            stacklevel=3,
        )


def open_split(config: DataConfig, split: str) -> OpenedSplit:
    """Open and validate every sequence of ``split``.

    With ``config.skip_bad_sequences`` a bad sequence is skipped with one
    :class:`~evstereo.data.errors.SkippedSequenceWarning`, and one more warning sums them up;
    without it the first bad sequence raises its :class:`~evstereo.data.errors.SequenceError`.

    Raises:
        DatasetError: also when every sequence was skipped, when the sequences differ in frame size,
            or when some have ground truth and others not.
    """
    root, split_dir, names = split_sequence_names(config, split)
    opened = OpenedSplit(split, [])
    for name in names:
        try:
            opened.sequences.append(DsecSequence(root, split_dir, name))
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


def _check_consistent(sequences: list[DsecSequence], split: str) -> None:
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
