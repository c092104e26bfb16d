"""The DSEC layout: the one place that spells its folders, file names and sequence names.

A DSEC-layout root (DSEC as the Concentration Net code arranges it, and what
:mod:`evstereo.synthetic` writes) holds ``train/`` and ``test/``, each with one folder per
sequence::

    <seq>/events/left/events.h5          DSEC events (Blosc/ZSTD, ms_to_idx, t_offset)
    <seq>/events/left/rectify_map.h5     float32 (H, W, 2): raw pixel -> rectified pixel
    <seq>/events/right/...               the same for the right camera
    <seq>/disparity/event/000002.png     uint16 = round(256 d), 0 = invalid, named by file index
    <seq>/disparity/timestamps.txt       one µs timestamp per PNG, in file order
    <seq>/calibration/cam_to_cam.yaml    DSEC's calibration (optional; only for depth)
    <seq>/<seq>.csv                      test sequences: "# timestamp_us, file_index" rows

DSEC's own download puts the test csvs in ``<root>/test_disparity_timestamps/<seq>.csv`` instead;
both places are read. DSEC numbers its 10 Hz disparity maps in steps of :data:`FILE_INDEX_STEP`
(``000000.png``, ``000002.png``, ...). The synthetic generator names its sequences
``synth_<family>_<split>_<index>`` (:func:`synthetic_sequence_name`, :func:`parse_synthetic_name`).

Only names and paths live here: reading and writing the files is the business of
:mod:`evstereo.events`, :mod:`evstereo.disparity_io` and the modules that use these paths.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from evstereo.events.dsec_h5 import DSEC_HEIGHT, DSEC_WIDTH

#: The two event cameras, in the order every pair is given.
CAMERAS = ("left", "right")
#: The folders under a root that hold sequences.
SPLIT_FOLDERS = ("train", "test")
#: DSEC's rectified event-camera size (H, W); the number lives with the DSEC ``events.h5`` reader,
#: which needs it as its default sensor size and lies below this layer.
SENSOR_SIZE = (DSEC_HEIGHT, DSEC_WIDTH)
#: The file index of the ``k``-th disparity map is ``FILE_INDEX_STEP * k``.
FILE_INDEX_STEP = 2
#: The first line of a test csv.
TEST_CSV_HEADER = "# timestamp_us, file_index"
#: What a sequence folder holds at its top level, besides a test sequence's ``<seq>.csv``.
SEQUENCE_ENTRIES = ("events", "disparity", "calibration")
#: The folder of DSEC's download that holds the test csvs, beside ``train/`` and ``test/``.
TEST_TIMESTAMPS_FOLDER = "test_disparity_timestamps"
EVENTS_FILE = "events.h5"
RECTIFY_MAP_FILE = "rectify_map.h5"
SYNTHETIC_PREFIX = "synth_"


def sequence_path(root: str | os.PathLike, split_folder: str, name: str) -> Path:
    """``<root>/<train|test>/<name>``."""
    return Path(root) / split_folder / name


def camera_path(sequence_dir: str | os.PathLike, camera: str) -> Path:
    """``<seq>/events/<camera>``: the folder of one camera's events and rectify map."""
    return Path(sequence_dir) / "events" / camera


def events_path(sequence_dir: str | os.PathLike, camera: str) -> Path:
    """``<seq>/events/<camera>/events.h5``."""
    return camera_path(sequence_dir, camera) / EVENTS_FILE


def rectify_map_path(sequence_dir: str | os.PathLike, camera: str) -> Path:
    """``<seq>/events/<camera>/rectify_map.h5``."""
    return camera_path(sequence_dir, camera) / RECTIFY_MAP_FILE


def rectify_map_beside(events_file: str | os.PathLike) -> Path:
    """The ``rectify_map.h5`` in the folder of a DSEC ``events.h5``."""
    return Path(events_file).parent / RECTIFY_MAP_FILE


def disparity_folder(sequence_dir: str | os.PathLike) -> Path:
    """``<seq>/disparity/event``: the ground-truth PNGs."""
    return Path(sequence_dir) / "disparity" / "event"


def disparity_file_name(file_index: int) -> str:
    """``000002.png`` for file index 2: a ground-truth map's (and a submission's) PNG name."""
    return f"{file_index:06d}.png"


def disparity_path(sequence_dir: str | os.PathLike, file_index: int) -> Path:
    """``<seq>/disparity/event/<file_index:06d>.png``."""
    return disparity_folder(sequence_dir) / disparity_file_name(file_index)


def file_index(map_number: int) -> int:
    """The DSEC file index of the ``map_number``-th (0, 1, ...) disparity map of a sequence."""
    return FILE_INDEX_STEP * map_number


def timestamps_path(sequence_dir: str | os.PathLike) -> Path:
    """``<seq>/disparity/timestamps.txt``."""
    return Path(sequence_dir) / "disparity" / "timestamps.txt"


def calibration_path(sequence_dir: str | os.PathLike) -> Path:
    """``<seq>/calibration/cam_to_cam.yaml``."""
    return Path(sequence_dir) / "calibration" / "cam_to_cam.yaml"


def test_csv_path(sequence_dir: str | os.PathLike) -> Path:
    """``<seq>/<seq>.csv``: where the synthetic writer puts a test sequence's frames."""
    sequence_dir = Path(sequence_dir)
    return sequence_dir / f"{sequence_dir.name}.csv"


def test_csv_candidates(root: str | os.PathLike, name: str) -> tuple[Path, Path]:
    """Where a test sequence's csv may be, in the order they are tried: ``<root>/test/<name>/<name>.csv``,
    then DSEC's ``<root>/test_disparity_timestamps/<name>.csv``."""
    return (
        test_csv_path(sequence_path(root, "test", name)),
        Path(root) / TEST_TIMESTAMPS_FOLDER / f"{name}.csv",
    )


def test_csv_text(rows: list[tuple[int, int]]) -> str:
    """A test csv's content: the header, then ``timestamp_us, file_index`` per row."""
    return TEST_CSV_HEADER + "\n" + "".join(f"{t}, {index}\n" for t, index in rows)


@dataclass(frozen=True)
class SyntheticName:
    """The parts of a synthetic sequence name ``synth_<family>_<split>_<index>``."""

    family: str
    split: str
    index: int


def synthetic_sequence_name(family: str, split: str, index: int, digits: int = 2) -> str:
    """``synth_indoor_test_00`` for ``("indoor", "test", 0)``; ``index`` zero-padded to ``digits``."""
    return f"{SYNTHETIC_PREFIX}{family}_{split}_{index:0{digits}d}"


def parse_synthetic_name(name: str) -> SyntheticName | None:
    """The parts of a name :func:`synthetic_sequence_name` makes, or None for any other name.

    >>> parse_synthetic_name("synth_indoor_test_03")
    SyntheticName(family='indoor', split='test', index=3)
    >>> parse_synthetic_name("zurich_city_00_a") is None
    True
    """
    if not name.startswith(SYNTHETIC_PREFIX):
        return None
    parts = name[len(SYNTHETIC_PREFIX) :].split("_")
    if len(parts) != 3:
        return None
    family, split, index = parts
    if not family.isalpha() or split not in SPLIT_FOLDERS or not index.isdigit():
        return None
    return SyntheticName(family, split, int(index))
