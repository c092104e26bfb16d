"""MVSEC behind the data-set seam: its files as downloaded, the ``indoor_flying`` splits of
Tulyakov et al. (ICCV 2019), depth ground truth as disparity.

Layout of a root (the folders and names of MVSEC's download; sources in ``docs/datasets.md``)::

    <root>/<scene>/<scene>N_data.hdf5     davis/{left,right}/events  float64 (E, 4): x, y, t, p
                                          (t: seconds, ROS clock; p: -1 / +1), not chunked
    <root>/<scene>/<scene>N_gt.hdf5       davis/left/depth_image_rect     float32 (F, H, W), metres,
                                          NaN = no depth (LZF, chunks (1, H, W));
                                          davis/left/depth_image_rect_ts  float64 (F,), seconds
    <root>/<scene>/<scene>_calib.zip      camchain-imucam-<scene>.yaml (Kalibr: cam0, cam1 with
                                          intrinsics, projection_matrix, resolution, ...) and
                                          <scene>_{left,right}_{x,y}_map.txt: for raw pixel (x, y),
                                          x_rect = x_map[y, x], y_rect = y_map[y, x]

(the zip may also be unpacked as a folder ``<scene>_calib/``). A sequence is named by its files'
stem, ``indoor_flying1``. Events are read lazily, µs = round(1e6 * t) in the ROS clock; depth
``Z`` becomes disparity ``f * b / Z`` with ``f * b = |P1[0, 3]|`` of the right camera's projection
matrix (``cam1.projection_matrix``), what Tulyakov et al.'s converter uses (19.94 for indoor_flying).

Splits (the protocol of ``dense_deep_event_stereo/dataset.py`` in tlkvstepan/event_stereo_ICCV2019):

* ``splitK_train`` (K = 1, 2, 3): the two ``indoor_flying`` sequences other than K, their training
  frames (:data:`TRAINING_FRAMES`);
* ``splitK_val`` / ``splitK_test``: sequence K's test frames (:data:`TEST_FRAMES`, the frames of Zhu
  et al.), shuffled as that code does (Python's ``random.seed(0); random.shuffle``), the first
  :data:`VALIDATION_FRAMES` for validation, the rest for test;
* ``train``, ``val``, ``test``: split 1's;
* any of these with ``_full``: every depth map of the same sequences instead of the protocol's
  frames (synthetic MVSEC-layout trees and one's own recordings), validation then taking
  ``min(200, n // 2)`` of the shuffled frames.
"""

from __future__ import annotations

import hashlib
import io
import random
import re
import zipfile
from pathlib import Path

import h5py
import numpy as np
import yaml

from evstereo.config import parse_yaml, yaml_problem
from evstereo.data.benchmark import StereoBenchmark
from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.depth_gt import check_focal_baseline, depth_from_disparity, disparity_from_depth
from evstereo.data.errors import DatasetError, SequenceError
from evstereo.data.rectification import RectifyLookup
from evstereo.data.representation import FrameRepresentation
from evstereo.data.source import StereoEventSource
from evstereo.events import Events, EventsError
from evstereo.io_utils import atomic_output, atomic_write_bytes, check_input_file
from evstereo.limits import MAX_CALIBRATION_BYTES, MAX_IMAGE_SIDE

#: The DAVIS 346 sensor (H, W).
SENSOR_SIZE = (260, 346)
CAMERAS = ("left", "right")
DATA_SUFFIX = "_data.hdf5"
GT_SUFFIX = "_gt.hdf5"
CALIB_SUFFIX = "_calib.zip"
EVENTS_FIELD = "davis/{camera}/events"
DEPTH_FIELD = "davis/left/depth_image_rect"
DEPTH_TS_FIELD = "davis/left/depth_image_rect_ts"
CALIB_YAML = "camchain-imucam-{scene}.yaml"
MAP_FILE = "{scene}_{camera}_{axis}_map.txt"
PROTOCOL_SCENE = "indoor_flying"
#: Frame ranges of the protocol (``range(start, stop)`` of depth-map indices), per sequence number.
TEST_FRAMES = {1: (140, 1201), 2: (120, 1421), 3: (73, 1616)}
TRAINING_FRAMES = {1: (80, 1260), 2: (160, 1580), 3: (125, 1815)}
VALIDATION_FRAMES = 200
SHUFFLE_SEED = 0
ROLES = ("train", "val", "test")
FULL_SUFFIX = "_full"
SPLIT_NAMES = tuple(
    f"{prefix}{role}{full}"
    for prefix in ("", "split1_", "split2_", "split3_")
    for role in ROLES
    for full in ("", FULL_SUFFIX)
)
#: Rows of the events dataset between two entries of a reader's coarse time index.
INDEX_STRIDE = 4096
LATE_TOLERANCE_US = 100_000
_NAME = re.compile(r"^([a-z]+(?:_[a-z]+)*)(\d+)$")


# -- names and splits --------------------------------------------------------------------------------
def parse_sequence_name(name: str) -> tuple[str, int] | None:
    """``("indoor_flying", 1)`` for ``indoor_flying1``; None for a name of another form."""
    match = _NAME.match(name)
    return (match.group(1), int(match.group(2))) if match else None


def data_path(root: Path, name: str) -> Path:
    scene, _ = parse_sequence_name(name)
    return Path(root) / scene / f"{name}{DATA_SUFFIX}"


def gt_path(root: Path, name: str) -> Path:
    scene, _ = parse_sequence_name(name)
    return Path(root) / scene / f"{name}{GT_SUFFIX}"


def calibration_path(root: Path, scene: str) -> Path:
    """``<root>/<scene>/<scene>_calib.zip`` (or the folder ``<scene>_calib/`` where it is unpacked)."""
    zipped = Path(root) / scene / f"{scene}{CALIB_SUFFIX}"
    unpacked = zipped.with_suffix("")
    return unpacked if unpacked.is_dir() and not zipped.exists() else zipped


def sequence_names(root: Path) -> list[str]:
    """Every ``<scene>N`` with a ``_data.hdf5`` under ``root/<scene>/`` (sorted)."""
    names = []
    for scene in sorted(p for p in Path(root).iterdir() if p.is_dir() and not p.name.startswith(".")):
        for path in sorted(scene.glob(f"{scene.name}*{DATA_SUFFIX}")):
            name = path.name[: -len(DATA_SUFFIX)]
            parsed = parse_sequence_name(name)
            if parsed is not None and parsed[0] == scene.name:
                names.append(name)
    return names


def detect(root: Path) -> bool:
    """Whether some ``root/<scene>/<scene>N_data.hdf5`` exists."""
    try:
        return bool(sequence_names(root))
    except OSError:
        return False


def parse_split(split: str) -> tuple[int, str, bool]:
    """``(split number, role, full)`` of an MVSEC split name.

    >>> parse_split("split3_val_full")
    (3, 'val', True)
    >>> parse_split("test")
    (1, 'test', False)
    """
    if split not in SPLIT_NAMES:
        raise DatasetError(f"unknown MVSEC split {split!r}; MVSEC splits: {', '.join(SPLIT_NAMES)}")
    full = split.endswith(FULL_SUFFIX)
    base = split[: -len(FULL_SUFFIX)] if full else split
    number, role = (int(base[5]), base[7:]) if base.startswith("split") else (1, base)
    return number, role, full


def split_sequences(number: int, role: str) -> list[str]:
    """The ``indoor_flying`` sequences of a role of split ``number``: the test sequence is ``number``."""
    others = [n for n in sorted(TEST_FRAMES) if n != number]
    return [f"{PROTOCOL_SCENE}{n}" for n in (others if role == "train" else [number])]


def split_frames(name: str, role: str, full: bool, num_maps: int, where: Path) -> np.ndarray:
    """The depth-map indices (sorted) of sequence ``name`` that a split of ``role`` uses.

    Raises:
        DatasetError: the sequence holds fewer depth maps than the protocol's frames need.
    """
    _, number = parse_sequence_name(name)
    if full:
        frames = list(range(num_maps))
    else:
        start, stop = (TRAINING_FRAMES if role == "train" else TEST_FRAMES)[number]
        if num_maps < stop:
            raise DatasetError(
                f"{where}: {DEPTH_FIELD} holds {num_maps} depth maps, but the protocol's {role} frames of "
                f"{name} run {start}..{stop - 1}; use the split's _full form for other recordings"
            )
        frames = list(range(start, stop))
    if role == "train":
        return np.array(frames, np.int64)
    shuffled = list(frames)
    random.Random(SHUFFLE_SEED).shuffle(shuffled)
    count = min(VALIDATION_FRAMES, len(shuffled) // 2) if full else VALIDATION_FRAMES
    chosen = shuffled[:count] if role == "val" else shuffled[count:]
    return np.array(sorted(chosen), np.int64)


def split_sequence_names(config: DataConfig, split: str) -> tuple[Path, str, list[str]]:
    """``(root, split, names)``: the split name travels as the "split folder", so that each
    sequence knows which of its frames the split uses (and the cache keeps the splits apart).

    Raises:
        DatasetError: no root, an unknown split, or a sequence of the split (or of
            ``config.sequences``) absent.
    """
    if not config.root:
        raise DatasetError("data.root is not set: give the MVSEC root (the folder holding indoor_flying/)")
    root = Path(config.root)
    number, role, _ = parse_split(split)
    names = split_sequences(number, role)
    found = sequence_names(root) if root.is_dir() else []
    for name in names:
        if name not in found:
            raise DatasetError(
                f"{data_path(root, name)}: sequence {name!r} of split {split!r} not found "
                f"(found: {', '.join(found) or 'none'})"
            )
    if config.sequences:
        for name in config.sequences:
            if name not in names:
                raise DatasetError(
                    f"sequence {name!r} is not in split {split!r} (which holds {', '.join(names)})"
                )
        names = [name for name in names if name in config.sequences]
    return root, split, names


# -- calibration ---------------------------------------------------------------------------------------
class MvsecCalibration:
    """One scene's calibration: both rectify maps and f * b.

    Attributes:
        maps: ``{"left": float32 (H, W, 2), "right": ...}``: raw pixel -> rectified pixel.
        focal_baseline: ``|cam1.projection_matrix[0][3]|``, pixel metres.
        focal_px: ``cam1.projection_matrix[0][0]``.
        path: the zip or folder read.
    """

    def __init__(self, path: Path, scene: str):
        self.path = path
        if not path.exists():
            raise DatasetError(f"{path}: calibration of scene {scene!r} not found")
        yaml_name = CALIB_YAML.format(scene=scene)
        map_names = [
            MAP_FILE.format(scene=scene, camera=camera, axis=axis)
            for camera in CAMERAS
            for axis in ("x", "y")
        ]
        files = _calibration_files(path, [yaml_name, *map_names])
        if yaml_name not in files:
            raise DatasetError(f"{path}: holds no {yaml_name}")
        where = f"{path}: {yaml_name}"
        try:
            chain = parse_yaml(files[yaml_name].decode(), aliases=True)
        except yaml.YAMLError as exc:
            raise DatasetError(f"{where}: not valid YAML ({yaml_problem(exc)})") from None
        except (UnicodeDecodeError, RecursionError) as exc:
            raise DatasetError(f"{where}: not valid YAML ({type(exc).__name__})") from None
        projection = _field(chain, ("cam1", "projection_matrix"), where)
        try:
            matrix = np.asarray(projection, dtype=np.float64)
        except (TypeError, ValueError):
            matrix = np.zeros(0)
        if matrix.ndim != 2 or matrix.shape[0] < 3 or matrix.shape[1] < 4:
            raise DatasetError(
                f"{where}: field 'cam1.projection_matrix' must be a 3x4 projection matrix holding the "
                f"baseline in [0][3], got {projection!r}"
            )
        self.focal_px = float(matrix[0, 0])
        self.focal_baseline = check_focal_baseline(
            abs(matrix[0, 3]), f"{where}: field 'cam1.projection_matrix[0][3]' (the baseline)"
        )
        self.maps = {camera: self._map(files, scene, camera) for camera in CAMERAS}
        if self.maps["left"].shape != self.maps["right"].shape:
            raise DatasetError(
                f"{path}: the right rectify map is {self.maps['right'].shape[:2]}, the left {self.maps['left'].shape[:2]}"
            )

    def _map(self, files: dict, scene: str, camera: str) -> np.ndarray:
        axes = []
        for axis in ("x", "y"):
            name = MAP_FILE.format(scene=scene, camera=camera, axis=axis)
            if name not in files:
                raise DatasetError(f"{self.path}: holds no {name}")
            try:
                values = np.loadtxt(io.BytesIO(files[name]), dtype=np.float64, ndmin=2)
            except ValueError as exc:
                raise DatasetError(f"{self.path}: {name}: not a table of numbers ({exc})") from None
            if not (1 <= values.shape[0] <= MAX_IMAGE_SIDE and 1 <= values.shape[1] <= MAX_IMAGE_SIDE):
                raise DatasetError(f"{self.path}: {name}: has shape {values.shape}")
            if not np.isfinite(values).all():
                raise DatasetError(f"{self.path}: {name}: holds NaN or infinite values")
            axes.append(values)
        if axes[0].shape != axes[1].shape:
            raise DatasetError(f"{self.path}: the x and y maps of the {camera} camera differ in shape")
        return np.stack(axes, axis=2).astype(np.float32)


def _calibration_files(path: Path, names: list[str]) -> dict[str, bytes]:
    """The bytes of the files ``names`` that a calibration zip or folder holds (those it lacks are
    left out), each read only up to :data:`~evstereo.limits.MAX_CALIBRATION_BYTES`.

    Raises:
        DatasetError: a file larger than that (a zip member is measured as it inflates, not by
            its declared size), one that is not a regular file, or an unreadable zip.
    """
    if path.is_dir():
        found = [name for name in names if (path / name).exists()]
        return {
            name: check_input_file(
                path / name, "calibration file", DatasetError, MAX_CALIBRATION_BYTES
            ).read_bytes()
            for name in found
        }
    check_input_file(path, "calibration zip", DatasetError)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise DatasetError(f"{path}: not a readable zip file ({exc})") from None
    with archive:
        members = {Path(name).name: name for name in archive.namelist()}
        files = {}
        for name in (n for n in names if n in members):
            try:
                with archive.open(members[name]) as member:
                    data = member.read(MAX_CALIBRATION_BYTES + 1)
            except (zipfile.BadZipFile, OSError, RuntimeError) as exc:
                raise DatasetError(f"{path}: {name}: cannot be read from the zip ({exc})") from None
            if len(data) > MAX_CALIBRATION_BYTES:
                raise DatasetError(
                    f"{path}: {name}: inflates to more than {MAX_CALIBRATION_BYTES // 2**20} MiB, more "
                    "than any calibration file (nothing more was read)"
                )
            files[name] = data
        return files


def _field(data, keys: tuple, where: str):
    node = data
    for i, key in enumerate(keys):
        if not isinstance(node, dict) or key not in node:
            raise DatasetError(f"{where}: missing field {'.'.join(keys[: i + 1])!r}")
        node = node[key]
    return node


# -- events ------------------------------------------------------------------------------------------
class MvsecEventReader:
    """An :class:`~evstereo.events.EventSource` over ``davis/<camera>/events`` of a ``_data.hdf5``,
    read lazily (the file opens on first use, in each process).

    Rows are ``(x, y, t, p)`` float64, ``t`` in seconds; a row's time is ``round(1e6 * t)`` µs.
    A coarse index (every :data:`INDEX_STRIDE`-th time) is read on first use and must not decrease;
    every slice read is checked sorted and inside the sensor.
    """

    def __init__(self, path: Path, camera: str, height: int, width: int):
        self.path, self.camera = Path(path), camera
        self.field = EVENTS_FIELD.format(camera=camera)
        self.name = f"{self.path}: {self.field}"
        self.height, self.width = int(height), int(width)
        self._file = None
        self._coarse = None
        self._length = check_events_field(self.path, self.field)

    def _events(self) -> h5py.Dataset:
        if self._file is None:
            self._file = h5py.File(self.path, "r")
        return self._file[self.field]

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __len__(self) -> int:
        return self._length

    def _times(self, start: int, stop: int, step: int = 1) -> np.ndarray:
        return np.round(self._events()[start:stop:step, 2] * 1e6).astype(np.int64)

    def read_times(self, start: int, stop: int) -> np.ndarray:
        """int64 (stop - start,) times of rows ``start:stop``, µs."""
        return self._times(start, stop)

    def _index(self) -> np.ndarray:
        if self._coarse is None:
            coarse = self._times(0, self._length, INDEX_STRIDE)
            backwards = np.flatnonzero(np.diff(coarse) < 0)
            if len(backwards):
                row = int(backwards[0] + 1) * INDEX_STRIDE
                raise EventsError(
                    f"{self.name}: timestamps out of order: column t decreases before row {row}"
                )
            self._coarse = coarse
        return self._coarse

    def time_range(self) -> tuple[int, int]:
        if not self._length:
            raise EventsError(f"{self.name}: holds no events")
        return int(self._times(0, 1)[0]), int(self._times(self._length - 1, self._length)[0])

    def first_at_or_after(self, t_us: int) -> int:
        """The first row with time >= ``t_us`` (``len(self)`` when none)."""
        coarse = self._index()
        block = int(np.searchsorted(coarse, t_us, side="left"))
        if block == 0:
            return 0
        start = (block - 1) * INDEX_STRIDE
        stop = min(block * INDEX_STRIDE + 1, self._length)
        return start + int(np.searchsorted(self._times(start, stop), t_us, side="left"))

    def read_rows(self, start: int, stop: int) -> Events:
        rows = self._events()[start:stop] if stop > start else np.zeros((0, 4))
        t = np.round(rows[:, 2] * 1e6).astype(np.int64)
        x, y, p = rows[:, 0], rows[:, 1], rows[:, 3]
        if not (np.array_equal(x, np.round(x)) and np.array_equal(y, np.round(y))):
            raise EventsError(f"{self.name}: x and y must be whole pixel numbers (rows {start}..{stop - 1})")
        try:
            return Events.from_arrays(
                x.astype(np.int64),
                y.astype(np.int64),
                t,
                p.astype(np.int64),
                self.height,
                self.width,
                source=f"{self.name} rows {start}..{stop - 1}",
            )
        except EventsError as exc:
            raise EventsError(str(exc)) from None

    def read_window(self, t0_us: int, t1_us: int) -> Events:
        return self.read_rows(self.first_at_or_after(t0_us), self.first_at_or_after(t1_us))

    def read_newest(self, count: int, before_us: int) -> Events:
        stop = self.first_at_or_after(before_us)
        return self.read_rows(max(0, stop - int(count)), stop)


def check_events_field(path: Path, field: str) -> int:
    """The number of events of ``field`` in ``path``, after checking it is an (E, 4) float table.

    Raises:
        DatasetError: the file unreadable, the field missing (a file of another data set) or of
            another shape or type.
    """
    try:
        with h5py.File(path, "r") as f:
            if field not in f:
                groups = ", ".join(sorted(f.keys())) or "nothing"
                raise DatasetError(
                    f"{path}: no dataset {field!r} (not an MVSEC {DATA_SUFFIX}? its top level holds {groups})"
                )
            dataset = f[field]
            if not isinstance(dataset, h5py.Dataset) or dataset.ndim != 2 or dataset.shape[1] != 4:
                raise DatasetError(
                    f"{path}: {field} must be a table of (x, y, t, p) rows, got {getattr(dataset, 'shape', dataset)}"
                )
            if dataset.dtype.kind != "f":
                raise DatasetError(
                    f"{path}: {field} holds {dataset.dtype}, expected float64 (x, y, t seconds, p)"
                )
            return int(dataset.shape[0])
    except OSError as exc:
        raise DatasetError(f"{path}: not a readable HDF5 file ({exc})") from None


# -- sequences ----------------------------------------------------------------------------------------
class MvsecSequence:
    """One MVSEC sequence under one split (the interface of :class:`~evstereo.data.benchmark.LabelledSequence`).

    Args:
        root: the MVSEC root.
        split_dir: the split name (which of the sequence's depth maps are frames).
        name: ``<scene>N``.

    Raises:
        SequenceError: naming the sequence, the file and the field.
    """

    def __init__(self, root: str | Path, split_dir: str, name: str):
        self.root, self.split_dir, self.name = Path(root), split_dir, name
        if parse_sequence_name(name) is None:
            raise SequenceError.about(name, self.root, "not an MVSEC sequence name such as indoor_flying1")
        scene, _ = parse_sequence_name(name)
        self.data_path, self.gt_path = data_path(self.root, name), gt_path(self.root, name)
        try:
            self.calibration = MvsecCalibration(calibration_path(self.root, scene), scene)
            self.height, self.width = (int(v) for v in self.calibration.maps["left"].shape[:2])
            for path in (self.data_path, self.gt_path):
                if not path.is_file():
                    raise DatasetError(f"{path}: file not found")
            readers = [
                MvsecEventReader(self.data_path, camera, self.height, self.width) for camera in CAMERAS
            ]
            lookups = [
                RectifyLookup(self.calibration.maps[camera], name=f"{self.calibration.path} ({camera} maps)")
                for camera in CAMERAS
            ]
            self.source = StereoEventSource(
                *readers, *lookups, rectification=f"x/y maps of {self.calibration.path}"
            )
            depth_times, num_maps = self._depth_times()
            _, role, full = parse_split(split_dir) if split_dir in SPLIT_NAMES else (1, "test", True)
            frames = split_frames(name, role, full, num_maps, self.gt_path)
        except (DatasetError, EventsError) as exc:
            if isinstance(exc, SequenceError):
                raise
            raise SequenceError(f"sequence {name!r}: {exc}", name) from None
        self.common_range = self.source.common_range
        timestamps = depth_times[frames]
        has_events = timestamps > self.common_range[0]
        late = np.flatnonzero(timestamps > self.common_range[1] + LATE_TOLERANCE_US)
        if len(late):
            raise SequenceError.about(
                name,
                self.gt_path,
                f"{DEPTH_TS_FIELD}[{int(frames[late[0]])}] = {int(timestamps[late[0]])} us lies after the last "
                f"event both cameras recorded ({self.common_range[1]} us)",
            )
        self.frames_without_events = int(np.count_nonzero(~has_events))
        if role == "train":
            frames, timestamps = frames[has_events], timestamps[has_events]
        self.timestamps = timestamps
        self.file_indices = frames
        self.fingerprint = {
            "events": [len(reader) for reader in readers],
            "common_range": list(self.common_range),
            "maps_sha256": hashlib.sha256(
                b"".join(np.ascontiguousarray(self.calibration.maps[c]).tobytes() for c in CAMERAS)
            ).hexdigest(),
            "frames_sha256": hashlib.sha256(timestamps.tobytes() + frames.tobytes()).hexdigest(),
        }
        self.close()

    def __len__(self) -> int:
        return len(self.timestamps)

    def __repr__(self) -> str:
        return f"MvsecSequence({self.split_dir}/{self.name}, frames={len(self)}, {self.height}x{self.width})"

    @property
    def has_ground_truth(self) -> bool:
        return True

    @property
    def focal_baseline(self) -> float:
        return self.calibration.focal_baseline

    def _depth_times(self) -> tuple[np.ndarray, int]:
        try:
            with h5py.File(self.gt_path, "r") as f:
                for field in (DEPTH_FIELD, DEPTH_TS_FIELD):
                    if field not in f:
                        raise DatasetError(
                            f"{self.gt_path}: no dataset {field!r} (not an MVSEC {GT_SUFFIX}?)"
                        )
                depth, times = f[DEPTH_FIELD], f[DEPTH_TS_FIELD][()]
                expected = (self.height, self.width)
                if depth.ndim != 3 or depth.shape[1:] != expected:
                    raise DatasetError(
                        f"{self.gt_path}: {DEPTH_FIELD} has shape {depth.shape}, expected (F, {expected[0]}, {expected[1]}) "
                        "as the calibration's maps"
                    )
                if times.shape != (depth.shape[0],):
                    raise DatasetError(
                        f"{self.gt_path}: {DEPTH_TS_FIELD} has shape {times.shape}, expected ({depth.shape[0]},)"
                    )
                num_maps = int(depth.shape[0])
        except OSError as exc:
            raise DatasetError(f"{self.gt_path}: not a readable HDF5 file ({exc})") from None
        if not np.isfinite(times).all():
            raise DatasetError(f"{self.gt_path}: {DEPTH_TS_FIELD} holds NaN or infinite times")
        times_us = np.round(times * 1e6).astype(np.int64)
        backwards = np.flatnonzero(np.diff(times_us) <= 0)
        if len(backwards):
            i = int(backwards[0]) + 1
            raise DatasetError(
                f"{self.gt_path}: {DEPTH_TS_FIELD}: timestamps out of order: entry {i} ({times[i]!r} s) "
                f"follows {times[i - 1]!r} s"
            )
        return times_us, num_maps

    def depth(self, index: int) -> np.ndarray:
        """float32 (H, W) depth map of frame ``index``, metres, NaN where there is none."""
        with h5py.File(self.gt_path, "r") as f:
            return f[DEPTH_FIELD][int(self.file_indices[index])]

    def disparity(self, index: int) -> np.ndarray:
        where = f"{self.gt_path}: {DEPTH_FIELD}[{int(self.file_indices[index])}]"
        try:
            return disparity_from_depth(self.depth(index), self.focal_baseline, "nan", where)
        except DatasetError as exc:
            raise SequenceError(f"sequence {self.name!r}: {exc}", self.name, self.gt_path) from None

    def representation(self, index: int, config: RepresentationConfig) -> FrameRepresentation:
        try:
            return self.source.representation(int(self.timestamps[index]), config)
        except EventsError as exc:
            raise SequenceError(f"sequence {self.name!r}: {exc}", self.name, self.data_path) from None

    def close(self) -> None:
        self.source.close()


def open_recording(root: Path, split_dir: str, name: str) -> StereoEventSource:
    """The two cameras of ``name``, rectified (the ground-truth file is checked, not read)."""
    return MvsecSequence(root, split_dir, name).source


# -- writing (synthetic MVSEC-layout trees, tests) ----------------------------------------------------
def write_sequence(
    root: str | Path,
    name: str,
    events: dict[str, Events],
    timestamps_us: np.ndarray,
    disparities: np.ndarray,
    rectify_maps: dict[str, np.ndarray],
    focal_px: float,
    baseline_m: float,
) -> None:
    """Write one sequence (and its scene's calibration, when absent) in MVSEC's layout.

    Args:
        root: the MVSEC root.
        name: ``<scene>N``.
        events: per camera, raw events (µs; written as seconds, float64, -1 / +1 polarity).
        timestamps_us: int64 (F,) the depth maps' times.
        disparities: float32 (F, H, W) left disparity, 0 = none (written as depth, NaN = none).
        rectify_maps: per camera, float32 (H, W, 2).
        focal_px, baseline_m: the rectified pair (``projection_matrix[0][3] = -f * b``).
    """
    root = Path(root)
    scene, _ = parse_sequence_name(name)
    folder = root / scene
    folder.mkdir(parents=True, exist_ok=True)
    calibration = calibration_path(root, scene)
    if not calibration.exists():
        _write_calibration(calibration, scene, rectify_maps, focal_px, baseline_m)
    with atomic_output(data_path(root, name)) as tmp:
        with h5py.File(tmp, "w") as f:
            for camera in CAMERAS:
                e = events[camera]
                rows = np.stack(
                    [e.x.astype(np.float64), e.y.astype(np.float64), e.t / 1e6, np.where(e.p > 0, 1.0, -1.0)],
                    axis=1,
                )
                f.create_dataset(EVENTS_FIELD.format(camera=camera), data=rows)
    fb = focal_px * baseline_m
    depth = np.stack([depth_from_disparity(d, fb, np.nan) for d in disparities])
    with atomic_output(gt_path(root, name)) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset(
                DEPTH_FIELD, data=depth, dtype="f4", chunks=(1, *depth.shape[1:]), compression="lzf"
            )
            f.create_dataset(DEPTH_TS_FIELD, data=np.asarray(timestamps_us, np.int64) / 1e6, dtype="f8")


def _write_calibration(path: Path, scene: str, maps: dict, focal_px: float, baseline_m: float) -> None:
    height, width = maps["left"].shape[:2]
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    cameras = {}
    for index, camera in enumerate(CAMERAS):
        tx = -focal_px * baseline_m if index else 0.0
        cameras[f"cam{index}"] = {
            "camera_model": "pinhole",
            "distortion_model": "equidistant",
            "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
            "intrinsics": [focal_px, focal_px, cx, cy],
            "resolution": [int(width), int(height)],
            "rectification_matrix": np.eye(3).tolist(),
            "projection_matrix": [[focal_px, 0.0, cx, tx], [0.0, focal_px, cy, 0.0], [0.0, 0.0, 1.0, 0.0]],
            "rostopic": f"/davis/{camera}/image_raw",
        }
    members = {CALIB_YAML.format(scene=scene): yaml.safe_dump(cameras, sort_keys=False).encode()}
    for camera in CAMERAS:
        for axis, channel in (("x", 0), ("y", 1)):
            text = io.StringIO()
            np.savetxt(text, maps[camera][:, :, channel].astype(np.float64), fmt="%.9g")
            members[MAP_FILE.format(scene=scene, camera=camera, axis=axis)] = text.getvalue().encode()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for member, data in members.items():
            archive.writestr(member, data)
    atomic_write_bytes(path, buffer.getvalue())


DATASET = StereoBenchmark(
    name="mvsec",
    title="MVSEC",
    sensor_size=SENSOR_SIZE,
    split_names=SPLIT_NAMES,
    detect=detect,
    check_split=parse_split,
    split_sequence_names=split_sequence_names,
    open_sequence=MvsecSequence,
    open_recording=open_recording,
    protocol="mvsec",
)
