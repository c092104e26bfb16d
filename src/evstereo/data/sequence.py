"""One sequence folder of a DSEC-layout tree: its stereo event source, frames and ground truth.

The folder ``ROOT/<train|test>/<name>/`` is laid out as :mod:`evstereo.data.layout` says (DSEC as
the Concentration Net code arranges it, and the synthetic generator's output): per camera
``events.h5`` and ``rectify_map.h5``, ``disparity/timestamps.txt`` with one timestamp (µs, the
events' clock) per ground-truth map, ``disparity/event/NNNNNN.png`` (the i-th file belongs to the
i-th timestamp) and, optionally (only for depth), ``calibration/cam_to_cam.yaml``.

Test sequences list the frames to predict in a csv (``# timestamp_us, file_index``), found where
:func:`~evstereo.data.layout.test_csv_candidates` says; their ground truth is used when
``disparity/event/`` exists (synthetic trees).

Frames before the first event both cameras recorded (always the first DSEC map) have no events:
training sequences drop them, test sequences keep them (with empty representations) so that a
benchmark submission covers every listed index; both count them in ``frames_without_events``.
A frame more than :data:`LATE_TOLERANCE_US` after the last event both cameras recorded is an error.

The sequence validates everything that is cheap at construction (files present, HDF5 layout,
time ranges, PNG headers) and closes its files again, so that it can be handed to worker processes,
where each reader reopens its file on first use.
"""

from __future__ import annotations

import hashlib
import struct
from pathlib import Path

import numpy as np

from evstereo.calibration import CalibrationError, StereoCalibration
from evstereo.data import layout
from evstereo.data.config import RepresentationConfig
from evstereo.data.errors import SequenceError
from evstereo.data.layout import CAMERAS
from evstereo.data.rectification import RectifyLookup
from evstereo.data.representation import FrameRepresentation
from evstereo.data.source import StereoEventSource
from evstereo.disparity_io import DisparityFileError, read_disparity_png
from evstereo.events import DsecEventReader, EventFileError, Events, EventsError, load_rectify_map
from evstereo.io_utils import InputFileError, check_input_file
from evstereo.limits import MAX_TIMESTAMPS_FILE_BYTES

LATE_TOLERANCE_US = 100_000
# What reading a damaged event file raises: the core's EventFileError (an OSError), EventsError for
# impossible values, and h5py's KeyError for a damaged object header.
_EVENT_FILE_ERRORS = (OSError, KeyError, EventsError)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class DsecSequence:
    """One sequence of a DSEC-layout root.

    Args:
        root: the DSEC-layout root.
        split_dir: ``"train"`` or ``"test"``: the folder under ``root`` holding the sequence.
        name: the sequence name (its folder).

    Attributes:
        name, split_dir, directory: where it is.
        source: the :class:`~evstereo.data.source.StereoEventSource` of its two event files and
            rectify maps; its read errors are :class:`SequenceError` naming the sequence and file.
        height, width: the rectified frame size (from the rectify maps).
        timestamps: int64 (N,) the frames' timestamps, µs, increasing.
        file_indices: int64 (N,) their DSEC file indices.
        has_ground_truth: whether :meth:`disparity` can be called.
        frames_without_events: frames listed with no event before them (see the module docstring).
        common_range: (first, last) µs, the time both cameras recorded (the source's).
        fingerprint: a digest of the inputs (event files, rectify maps, frames), to tell a cache
            built from other files.

    Raises:
        SequenceError: naming the sequence and the file, for anything missing or invalid.
    """

    def __init__(self, root: str | Path, split_dir: str, name: str):
        self.name = name
        self.split_dir = split_dir
        self.root = Path(root)
        self.directory = layout.sequence_path(self.root, split_dir, name)
        if not self.directory.is_dir():
            raise self._error(self.directory, "sequence folder not found")
        maps = {camera: self._rectify_map(camera) for camera in CAMERAS}
        if maps["left"].shape != maps["right"].shape:
            raise self._error(
                layout.rectify_map_path(self.directory, "right"),
                f"rectify map has shape {maps['right'].shape}, the left one {maps['left'].shape}",
            )
        self.height, self.width = (int(v) for v in maps["left"].shape[:2])
        self.readers = {
            camera: _CheckedReader(
                DsecEventReader(layout.events_path(self.directory, camera), self.height, self.width), name
            )
            for camera in CAMERAS
        }
        ranges = {camera: self._event_range(camera) for camera in CAMERAS}
        self.source = self._stereo_source(maps)
        self.common_range = self.source.common_range
        timestamps, file_indices, gt_paths, frames_file = self._frames()
        self.fingerprint = _fingerprint(self.readers, ranges, maps, timestamps, file_indices)
        has_events = timestamps > self.common_range[0]
        self._check_frame_times(timestamps, has_events, frames_file)
        self.frames_without_events = int(np.count_nonzero(~has_events))
        if split_dir == "train":
            keep = np.flatnonzero(has_events)
            timestamps, file_indices = timestamps[keep], file_indices[keep]
            gt_paths = None if gt_paths is None else [gt_paths[i] for i in keep]
        self.timestamps = timestamps
        self.file_indices = file_indices
        self._gt_paths = gt_paths
        self.close()

    # -- frames --------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.timestamps)

    def __repr__(self) -> str:
        return f"DsecSequence({self.split_dir}/{self.name}, frames={len(self)}, {self.height}x{self.width})"

    @property
    def has_ground_truth(self) -> bool:
        return self._gt_paths is not None

    def disparity(self, index: int) -> np.ndarray:
        """Ground-truth disparity of frame ``index``: float32 (H, W) pixels, 0 where invalid."""
        if self._gt_paths is None:
            raise self._error(layout.disparity_folder(self.directory), "this sequence has no ground truth")
        path = self._gt_paths[index]
        try:
            return read_disparity_png(path, (self.height, self.width))
        except DisparityFileError as exc:
            raise self._error(path, str(exc)) from exc

    # -- events --------------------------------------------------------------------------------
    def representation(self, index: int, config: RepresentationConfig) -> FrameRepresentation:
        """MES codes and motion maps of frame ``index``, built from the event files."""
        return self.source.representation(int(self.timestamps[index]), config)

    def close(self) -> None:
        """Close the event files (they reopen on the next read)."""
        self.source.close()

    # -- calibration ---------------------------------------------------------------------------
    @property
    def calibration_path(self) -> Path:
        return layout.calibration_path(self.directory)

    @property
    def focal_baseline(self) -> float | None:
        """f * b (pixel metres) from ``calibration/cam_to_cam.yaml``, or None without that file."""
        if not self.calibration_path.is_file():
            return None
        return self.load_calibration().focal_baseline

    def load_calibration(self) -> StereoCalibration:
        """The sequence's ``calibration/cam_to_cam.yaml`` (event cameras 0 and 3)."""
        try:
            return StereoCalibration.from_dsec_yaml(self.calibration_path)
        except CalibrationError as exc:
            raise self._error(self.calibration_path, str(exc)) from exc

    # -- validation ----------------------------------------------------------------------------
    def _error(self, path: Path, problem: str) -> SequenceError:
        return SequenceError.about(self.name, path, problem)

    def _stereo_source(self, maps: dict) -> StereoEventSource:
        readers = [self.readers[camera] for camera in CAMERAS]
        lookups = [RectifyLookup(maps[camera]) for camera in CAMERAS]
        try:
            rectification = f"{layout.RECTIFY_MAP_FILE} of each camera"
            return StereoEventSource(*readers, *lookups, rectification=rectification)
        except SequenceError:
            raise
        except ValueError as exc:  # the cameras' recordings do not overlap
            raise self._error(self.readers["right"].path, str(exc)) from exc

    def _rectify_map(self, camera: str) -> np.ndarray:
        path = layout.rectify_map_path(self.directory, camera)
        try:
            return load_rectify_map(path)
        except EventFileError as exc:
            raise self._error(path, str(exc)) from exc

    def _event_range(self, camera: str) -> tuple[int, int]:
        reader = self.readers[camera]
        first_last = reader.time_range()
        if len(reader) == 0:
            raise self._error(reader.path, "the file holds no events")
        return first_last

    def _frames(self) -> tuple[np.ndarray, np.ndarray, list[Path] | None, Path]:
        """Timestamps, file indices, ground-truth PNGs (or None) and the file that listed the frames."""
        gt_dir = layout.disparity_folder(self.directory)
        if self.split_dir == "test":
            csv_path = self._test_csv()
            timestamps, file_indices = _read_csv(csv_path, self.name)
            gt_paths = None
            if gt_dir.is_dir():
                gt_paths = [layout.disparity_path(self.directory, index) for index in file_indices]
                for path in gt_paths:
                    self._check_png(path)
            return timestamps, file_indices, gt_paths, csv_path
        timestamps_path = layout.timestamps_path(self.directory)
        timestamps = _read_timestamps(timestamps_path, self.name)
        if not gt_dir.is_dir():
            raise self._error(gt_dir, "ground-truth folder not found")
        gt_paths = sorted(gt_dir.glob("*.png"))
        if len(gt_paths) != len(timestamps):
            raise self._error(
                timestamps_path, f"lists {len(timestamps)} timestamps but {gt_dir} holds {len(gt_paths)} PNGs"
            )
        bad_name = next((p for p in gt_paths if not p.stem.isdigit()), None)
        if bad_name is not None:
            raise self._error(bad_name, "ground-truth PNG names must be file indices such as 000002.png")
        for path in gt_paths:
            self._check_png(path)
        file_indices = np.array([int(p.stem) for p in gt_paths], dtype=np.int64)
        return timestamps, file_indices, gt_paths, timestamps_path

    def _test_csv(self) -> Path:
        candidates = layout.test_csv_candidates(self.root, self.name)
        for path in candidates:
            if path.is_file():
                return path
        raise self._error(candidates[0], f"test timestamps csv not found (nor {candidates[1]})")

    def _check_png(self, path: Path) -> None:
        """The PNG header says 16-bit grayscale of the sequence's size (reads 26 bytes of a regular
        file: a FIFO would block the read forever)."""
        try:
            check_input_file(path, "ground-truth PNG")
        except InputFileError as exc:
            raise self._error(path, str(exc)) from None
        try:
            with open(path, "rb") as f:
                header = f.read(26)
        except OSError as exc:
            raise self._error(path, f"ground-truth PNG not readable ({exc.strerror or exc})") from exc
        if len(header) < 26 or not header.startswith(_PNG_SIGNATURE) or header[12:16] != b"IHDR":
            raise self._error(path, "not a PNG file")
        width, height, bit_depth, color_type = struct.unpack(">IIBB", header[16:26])
        if bit_depth != 16 or color_type != 0:
            raise self._error(
                path,
                f"expected a 16-bit grayscale PNG, got bit depth {bit_depth} and colour type {color_type}",
            )
        if (height, width) != (self.height, self.width):
            raise self._error(
                path, f"ground truth is {height}x{width} but the rectify maps are {self.height}x{self.width}"
            )

    def _check_frame_times(self, timestamps: np.ndarray, has_events: np.ndarray, frames_file: Path) -> None:
        first, last = self.common_range
        if not has_events.any():
            raise self._error(
                frames_file,
                f"all {len(timestamps)} timestamps lie before the events start at {first} us "
                "(are they in the clock of the event files, t_offset included?)",
            )
        late = np.flatnonzero(timestamps > last + LATE_TOLERANCE_US)
        if len(late):
            raise self._error(
                frames_file,
                f"timestamp {int(timestamps[late[0]])} us (frame {int(late[0])}) lies outside the events' "
                f"range [{first}, {last}] us that both cameras recorded",
            )


class _CheckedReader:
    """An :class:`~evstereo.events.EventSource` over one camera's reader whose read errors become
    :class:`SequenceError` naming the sequence and the file."""

    def __init__(self, reader: DsecEventReader, sequence: str):
        self.reader, self.sequence = reader, sequence
        self.name, self.path = reader.name, reader.path
        self.height, self.width = reader.height, reader.width

    def _checked(self, read, *args):
        try:
            return read(*args)
        except _EVENT_FILE_ERRORS as exc:
            if isinstance(exc, (EventFileError, EventsError)):
                problem = str(exc)
            else:  # h5py's KeyError for a damaged object header
                problem = f"damaged HDF5 file ({exc.args[0] if exc.args else exc})"
            raise SequenceError.about(self.sequence, self.path, problem) from exc

    def __len__(self) -> int:
        return self._checked(len, self.reader)

    @property
    def t_offset(self) -> int:
        return self._checked(getattr, self.reader, "t_offset")

    def time_range(self) -> tuple[int, int]:
        return self._checked(self.reader.time_range)

    def read_newest(self, count: int, before_us: int) -> Events:
        return self._checked(self.reader.read_newest, count, before_us)

    def read_window(self, t0_us: int, t1_us: int) -> Events:
        return self._checked(self.reader.read_window, t0_us, t1_us)

    def close(self) -> None:
        self.reader.close()


def _read_timestamps(path: Path, sequence: str) -> np.ndarray:
    """``disparity/timestamps.txt``: one integer per line, strictly increasing -> int64 (N,)."""
    rows = _read_integer_rows(path, sequence, columns=1)
    return rows[:, 0]


def _read_csv(path: Path, sequence: str) -> tuple[np.ndarray, np.ndarray]:
    """A test csv ``timestamp_us, file_index`` per line (``#`` comments) -> two int64 (N,)."""
    rows = _read_integer_rows(path, sequence, columns=2)
    return rows[:, 0], rows[:, 1]


def _read_integer_rows(path: Path, sequence: str, columns: int) -> np.ndarray:
    try:
        check_input_file(path, "timestamps file", max_bytes=MAX_TIMESTAMPS_FILE_BYTES)
    except InputFileError as exc:
        raise SequenceError.about(sequence, path, str(exc)) from None
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = [field.strip() for field in text.split(",")]
        if len(fields) != columns or not all(f.lstrip("-").isdigit() for f in fields):
            expected = "one integer" if columns == 1 else f"{columns} comma-separated integers"
            raise SequenceError.about(sequence, path, f"line {number}: expected {expected}, got {line!r}")
        rows.append([int(f) for f in fields])
    if not rows:
        raise SequenceError.about(sequence, path, "lists no frames")
    table = np.array(rows, dtype=np.int64)
    backwards = np.flatnonzero(np.diff(table[:, 0]) <= 0)
    if len(backwards):
        i = int(backwards[0]) + 1
        raise SequenceError.about(
            sequence, path, f"timestamps must increase: entry {i} ({table[i, 0]}) follows {table[i - 1, 0]}"
        )
    return table


def _fingerprint(readers, ranges, maps, timestamps, file_indices) -> dict:
    cameras = {
        camera: {
            "events": len(readers[camera]),
            "t_offset": readers[camera].t_offset,
            "first_us": ranges[camera][0],
            "last_us": ranges[camera][1],
            "rectify_map_sha256": hashlib.sha256(np.ascontiguousarray(maps[camera]).tobytes()).hexdigest(),
        }
        for camera in CAMERAS
    }
    frames = hashlib.sha256(timestamps.tobytes() + file_indices.tobytes()).hexdigest()
    return {**cameras, "frames_sha256": frames}
