"""DSEC behind the data-set seam (:mod:`evstereo.data.benchmark`): its splits, sequences and recordings.

The layout's names and paths are :mod:`evstereo.data.layout`'s, a sequence is a
:class:`~evstereo.data.sequence.DsecSequence`, the split names are :mod:`evstereo.data.splits`'s
(official, ablation, night, synthetic families). A root is DSEC-layout when it holds ``train/`` or
``test/``; the synthetic generator writes this layout by default.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from evstereo.data import layout
from evstereo.data.benchmark import StereoBenchmark
from evstereo.data.config import DataConfig
from evstereo.data.errors import DatasetError, UnknownFamilyWarning
from evstereo.data.rectification import RectifyLookup
from evstereo.data.sequence import DsecSequence
from evstereo.data.source import StereoEventSource
from evstereo.data.splits import (
    FAMILY_SEPARATOR,
    SPLIT_NAMES,
    family_of,
    parse_split,
    select_sequences,
    split_directory,
    split_families,
)
from evstereo.events import DsecEventReader, EventFileError, load_rectify_map


def detect(root: Path) -> bool:
    """Whether ``root`` holds ``train/`` or ``test/`` (a DSEC-layout root)."""
    return any((Path(root) / folder).is_dir() for folder in layout.SPLIT_FOLDERS)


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


def open_unlabelled_sequence(root: Path, split_dir: str, name: str) -> StereoEventSource:
    """The stereo source of ``root/split_dir/name`` from its event files and rectify maps only.

    Raises:
        DatasetError: naming the file that is missing or unreadable, or the two cameras not
            overlapping in time.
    """
    sequence = layout.sequence_path(root, split_dir, name)
    readers, lookups = [], []
    for camera in layout.CAMERAS:
        events_path = layout.events_path(sequence, camera)
        map_path = layout.rectify_map_path(sequence, camera)
        for path in (events_path, map_path):
            if not path.is_file():
                raise DatasetError(f"{path}: file not found (sequence {name!r})")
        try:
            rectify_map = load_rectify_map(map_path)
            reader = DsecEventReader(events_path, *rectify_map.shape[:2])
            empty = len(reader) == 0
        except (OSError, KeyError, ValueError, EventFileError) as exc:
            raise DatasetError(f"{events_path}: not readable as DSEC events ({exc})") from exc
        if empty:
            raise DatasetError(f"{events_path}: the file holds no events (sequence {name!r})")
        readers.append(reader)
        lookups.append(RectifyLookup(rectify_map))
    try:
        return StereoEventSource(
            *readers, *lookups, rectification=f"{layout.RECTIFY_MAP_FILE} of each camera"
        )
    except ValueError as exc:
        raise DatasetError(f"sequence {name!r} of {root}: {exc}") from exc


DATASET = StereoBenchmark(
    name="dsec",
    title="DSEC",
    sensor_size=layout.SENSOR_SIZE,
    split_names=SPLIT_NAMES,
    detect=detect,
    check_split=parse_split,
    split_sequence_names=split_sequence_names,
    open_sequence=DsecSequence,
    open_recording=open_unlabelled_sequence,
)
