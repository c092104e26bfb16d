"""M3ED behind the data-set seam: its per-sequence HDF5 files as downloaded, depth as rectified disparity.

Layout of a root (M3ED's processed files; sources in ``docs/datasets.md``)::

    <root>/<seq>/<seq>_data.h5        /prophesee/{left,right}/x, y  uint16 (E,); t int64 (E,) µs;
                                      p int8 (E,) 1 = ON, 0 = OFF (LZF, chunks 40000);
                                      ms_map_idx uint64: first event with t >= 1000 * ms;
                                      calib/: camera_model, distortion_model (pinhole, radtan),
                                      distortion_coeffs (4,), intrinsics [fx, fy, cx, cy],
                                      resolution [W, H], T_to_prophesee_left (4, 4)
    <root>/<seq>/<seq>_depth_gt.h5    /depth/prophesee/left  float32 (F, H, W) metres, +inf = no
                                      depth, in the left camera's raw (distorted) image (LZF,
                                      chunks (1, H, W)); /ts float64 (F,) µs; /ts_map_prophesee_left

Neither file holds a rectification: the pair is rectified here from the stored calibration
(OpenCV's ``stereoRectify`` with zero disparity, alpha 0, as M3ED's own ``kalibr_to_opencv``), each
camera's events through the map of ``undistortPoints`` (raw pixel -> rectified pixel), and every
LiDAR depth pixel is moved into the rectified left image (its ray undistorted, rotated, projected;
the nearest point wins a pixel) where it becomes disparity ``f * b / Z``. A pair whose calibration
is already rectified (no distortion, no rotation, the same intrinsics; the synthetic trees) is
taken as it is, without resampling.

Splits: ``train`` and ``test`` as M3ED's ``dataset_list.yaml`` marks its files
(``is_test_file``; the test files' ground truth is held back by its authors, so ``test`` is
evaluated only where a depth file is present), each optionally restricted by a name prefix for the
platform and scene: ``train:car``, ``test:falcon_outdoor_day``, ``train:spot+falcon``. The
synthetic generator's test sequences (``synth_<family>_test_<i>``) belong to ``test``; every other
name (one's own recordings) to ``train``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import h5py
import numpy as np

from evstereo.data.benchmark import StereoBenchmark
from evstereo.data.config import DataConfig, RepresentationConfig
from evstereo.data.depth_gt import check_focal_baseline, depth_from_disparity
from evstereo.data.errors import DatasetError, SequenceError
from evstereo.data.layout import parse_synthetic_name
from evstereo.data.rectification import RectifyLookup
from evstereo.data.representation import FrameRepresentation
from evstereo.data.source import StereoEventSource
from evstereo.events import Events, EventsError
from evstereo.io_utils import atomic_output

SENSOR_SIZE = (720, 1280)
CAMERAS = ("left", "right")
DATA_SUFFIX = "_data.h5"
DEPTH_SUFFIX = "_depth_gt.h5"
EVENT_GROUP = "prophesee/{camera}"
CALIB_GROUP = "prophesee/{camera}/calib"
DEPTH_FIELD = "depth/prophesee/left"
DEPTH_TS_FIELD = "ts"
CHUNK_EVENTS = 40_000
#: ``is_test_file: True`` in M3ED's ``dataset_list.yaml``.
TEST_SEQUENCES = (
    "car_forest_sand_2",
    "car_urban_day_ucity_big_loop",
    "car_urban_day_schuylkill_tunnel",
    "car_urban_night_schuylkill_tunnel",
    "car_urban_night_ucity_big_loop",
    "falcon_forest_road_3",
    "falcon_into_forest_3",
    "falcon_outdoor_day_penno_parking_3",
    "falcon_outdoor_day_fast_flight_3",
    "spot_forest_road_2",
    "spot_outdoor_day_skatepark_3",
    "spot_outdoor_day_penno_building_loop",
    "spot_outdoor_night_penno_building_loop",
)
BASE_SPLITS = ("train", "test")
SPLIT_NAMES = ("train", "test", "train:<prefix>[+<prefix>]", "test:<prefix>[+<prefix>]")
LATE_TOLERANCE_US = 100_000


def data_path(root: Path, name: str) -> Path:
    return Path(root) / name / f"{name}{DATA_SUFFIX}"


def depth_path(root: Path, name: str) -> Path:
    return Path(root) / name / f"{name}{DEPTH_SUFFIX}"


def sequence_names(root: Path) -> list[str]:
    """Every ``<seq>`` with ``<root>/<seq>/<seq>_data.h5`` (sorted)."""
    return sorted(
        p.name
        for p in Path(root).iterdir()
        if p.is_dir() and not p.name.startswith(".") and data_path(root, p.name).is_file()
    )


def detect(root: Path) -> bool:
    try:
        return bool(sequence_names(root))
    except OSError:
        return False


def parse_split(split: str) -> tuple[str, tuple[str, ...]]:
    """``("train", ("car", "spot"))`` for ``train:car+spot``."""
    base, _, prefixes = split.partition(":")
    if base not in BASE_SPLITS or (":" in split and not prefixes):
        raise DatasetError(f"unknown M3ED split {split!r}; M3ED splits: {', '.join(SPLIT_NAMES)}")
    return base, tuple(p for p in prefixes.split("+") if p)


def split_sequence_names(config: DataConfig, split: str) -> tuple[Path, str, list[str]]:
    if not config.root:
        raise DatasetError(
            "data.root is not set: give the M3ED root (the folder holding one folder per sequence)"
        )
    base, prefixes = parse_split(split)
    root = Path(config.root)
    found = sequence_names(root) if root.is_dir() else []
    names = [n for n in found if is_test_sequence(n) == (base == "test")]
    if prefixes:
        names = [n for n in names if any(n.startswith(p) for p in prefixes)]
    if config.sequences:
        for name in config.sequences:
            if name not in found:
                raise DatasetError(f"{data_path(root, name)}: sequence {name!r} not found")
            if name not in names:
                raise DatasetError(
                    f"sequence {name!r} is not in split {split!r} (which holds {', '.join(names)})"
                )
        names = [n for n in names if n in config.sequences]
    if not names:
        raise DatasetError(
            f"split {split!r} of {root} holds no sequences (found: {', '.join(found) or 'none'})"
        )
    return root, base, names


def is_test_sequence(name: str) -> bool:
    """Whether ``name`` is one of M3ED's test files or a synthetic test sequence."""
    synthetic = parse_synthetic_name(name)
    return name in TEST_SEQUENCES or (synthetic is not None and synthetic.split == "test")


# -- calibration and rectification ----------------------------------------------------------------------
class M3edRectification:
    """The rectified pair of a ``_data.h5``'s calibration.

    Attributes:
        maps: per camera float32 (H, W, 2): raw pixel -> rectified pixel.
        focal_px, baseline_m, focal_baseline: the rectified pair.
        camera_matrix, distortion: the left camera's raw intrinsics (for the depth maps).
        rotation, projection: the left camera's rectifying rotation (3, 3) and projection (3, 4).
        identity: the calibration was rectified already (no resampling).
    """

    def __init__(self, path: Path):
        cams = {camera: read_calib(path, camera) for camera in CAMERAS}
        left, right = cams["left"], cams["right"]
        self.width, self.height = (int(v) for v in left["resolution"])
        if tuple(int(v) for v in right["resolution"]) != (self.width, self.height):
            raise DatasetError(
                f"{path}: the cameras' calib/resolution differ: {left['resolution']} and {right['resolution']}"
            )
        right_in_left = np.asarray(right["T_to_prophesee_left"], np.float64)
        left_from_right_t = right_in_left[:3, 3]
        if not np.isfinite(left_from_right_t).all() or np.linalg.norm(left_from_right_t) <= 0:
            raise DatasetError(
                f"{path}: {CALIB_GROUP.format(camera='right')}/T_to_prophesee_left has no baseline (translation {left_from_right_t.tolist()})"
            )
        k = {c: _camera_matrix(cams[c]["intrinsics"]) for c in CAMERAS}
        d = {c: np.asarray(cams[c]["distortion_coeffs"], np.float64) for c in CAMERAS}
        self.camera_matrix, self.distortion = k["left"], d["left"]
        right_from_left = np.linalg.inv(right_in_left)
        rotation, translation = right_from_left[:3, :3], right_from_left[:3, 3]
        self.identity = (
            not any(d[c].any() for c in CAMERAS)
            and np.array_equal(rotation, np.eye(3))
            and np.array_equal(k["left"], k["right"])
            and translation[1] == 0
            and translation[2] == 0
        )
        if self.identity:
            self.rotation = np.eye(3)
            self.projection = np.hstack([k["left"], np.zeros((3, 1))])
            self.focal_px = float(k["left"][0, 0])
            self.baseline_m = float(abs(translation[0]))
            y, x = np.mgrid[0 : self.height, 0 : self.width].astype(np.float32)
            identity = np.stack([x, y], axis=2)
            self.maps = {c: identity for c in CAMERAS}
        else:
            size = (self.width, self.height)
            r0, r1, p0, p1, *_ = cv2.stereoRectify(
                k["left"],
                d["left"],
                k["right"],
                d["right"],
                size,
                np.ascontiguousarray(rotation),
                translation.reshape(3, 1),  # a column: OpenCV refuses a flat (3,) translation
                flags=cv2.CALIB_ZERO_DISPARITY,
                alpha=0,
            )
            self.rotation, self.projection = r0, p0
            self.focal_px = float(p0[0, 0])
            self.baseline_m = float(abs(p1[0, 3]) / p1[0, 0])
            grid = np.stack(np.meshgrid(np.arange(self.width), np.arange(self.height)), axis=2).reshape(
                -1, 1, 2
            )
            self.maps = {
                c: cv2.undistortPoints(grid.astype(np.float64), k[c], d[c], R=r, P=p)
                .reshape(self.height, self.width, 2)
                .astype(np.float32)
                for c, r, p in (("left", r0, p0), ("right", r1, p1))
            }
        self.focal_baseline = check_focal_baseline(
            self.focal_px * self.baseline_m, f"{path}: calib (rectified f * b)"
        )

    def disparity(self, depth: np.ndarray, where: str) -> np.ndarray:
        """float32 (H, W) rectified left disparity of a raw left depth map (+inf = none)."""
        depth = np.asarray(depth, np.float64)
        if np.isnan(depth).any():
            raise DatasetError(f"{where}: holds NaN depth; M3ED marks pixels without depth with +inf")
        finite = np.isfinite(depth)
        bad = finite & (depth <= 0)
        if bad.any():
            row, column = (int(v) for v in np.argwhere(bad)[0])
            raise DatasetError(
                f"{where}: depth {depth[row, column]} m at pixel (x={column}, y={row}); a depth must be positive"
            )
        out = np.zeros(depth.shape, np.float32)
        if self.identity:
            out[finite] = (self.focal_baseline / depth[finite]).astype(np.float32)
            return out
        rows, columns = np.nonzero(finite)
        z = depth[rows, columns]
        pixels = np.stack([columns, rows], axis=1).astype(np.float64).reshape(-1, 1, 2)
        rays = cv2.undistortPoints(pixels, self.camera_matrix, self.distortion).reshape(-1, 2)
        points = np.column_stack([rays * z[:, None], z]) @ self.rotation.T
        keep = points[:, 2] > 0
        points = points[keep]
        u = np.rint(self.projection[0, 0] * points[:, 0] / points[:, 2] + self.projection[0, 2]).astype(
            np.int64
        )
        v = np.rint(self.projection[1, 1] * points[:, 1] / points[:, 2] + self.projection[1, 2]).astype(
            np.int64
        )
        inside = (u >= 0) & (u < depth.shape[1]) & (v >= 0) & (v < depth.shape[0])
        disparity = (self.focal_baseline / points[inside, 2]).astype(np.float32)
        np.maximum.at(out, (v[inside], u[inside]), disparity)
        return out


def read_calib(path: Path, camera: str) -> dict:
    group = CALIB_GROUP.format(camera=camera)
    fields = ("intrinsics", "distortion_coeffs", "resolution", "T_to_prophesee_left")
    with h5py.File(path, "r") as f:
        if group not in f:
            raise DatasetError(
                f"{path}: no group {group!r} (not an M3ED {DATA_SUFFIX} with its calibration?)"
            )
        calib = {}
        for field in fields:
            if field not in f[group]:
                raise DatasetError(f"{path}: {group} has no {field!r}")
            calib[field] = np.asarray(f[group][field][()], np.float64)
        model = f[group]["distortion_model"][()] if "distortion_model" in f[group] else b"radtan"
    model = model.decode() if isinstance(model, bytes) else str(model)
    if model != "radtan":
        raise DatasetError(f"{path}: {group}/distortion_model is {model!r}; M3ED's event cameras are radtan")
    shapes = {
        "intrinsics": (4,),
        "distortion_coeffs": (4,),
        "resolution": (2,),
        "T_to_prophesee_left": (4, 4),
    }
    for field, shape in shapes.items():
        if calib[field].shape != shape or not np.isfinite(calib[field]).all():
            raise DatasetError(
                f"{path}: {group}/{field} must be finite numbers of shape {shape}, got {calib[field].tolist()}"
            )
    return calib


def _camera_matrix(intrinsics: np.ndarray) -> np.ndarray:
    fx, fy, cx, cy = intrinsics
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


# -- events -----------------------------------------------------------------------------------------
class M3edEventReader:
    """An :class:`~evstereo.events.EventSource` over ``/prophesee/<camera>`` of a ``_data.h5``,
    lazily opened; slices are found through ``ms_map_idx`` and checked sorted as they are read."""

    def __init__(self, path: Path, camera: str, height: int, width: int):
        self.path, self.group = Path(path), EVENT_GROUP.format(camera=camera)
        self.name = f"{self.path}: {self.group}"
        self.height, self.width = int(height), int(width)
        self._file = None
        with h5py.File(self.path, "r") as f:
            for field in ("x", "y", "t", "p", "ms_map_idx"):
                if f"{self.group}/{field}" not in f:
                    raise DatasetError(
                        f"{self.path}: no dataset '{self.group}/{field}' (not an M3ED {DATA_SUFFIX}?)"
                    )
            self._length = int(f[self.group]["t"].shape[0])
            if any(f[self.group][k].shape != (self._length,) for k in "xyp"):
                raise DatasetError(f"{self.path}: {self.group}/x, y, t, p differ in length")

    def _g(self) -> h5py.Group:
        if self._file is None:
            self._file = h5py.File(self.path, "r")
        return self._file[self.group]

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __len__(self) -> int:
        return self._length

    def time_range(self) -> tuple[int, int]:
        if not self._length:
            raise EventsError(f"{self.name}: holds no events")
        t = self._g()["t"]
        return int(t[0]), int(t[self._length - 1])

    def first_at_or_after(self, t_us: int) -> int:
        index = self._g()["ms_map_idx"]
        ms = int(t_us) // 1000
        if ms < 0:
            return 0
        start = int(index[ms]) if ms < len(index) else (int(index[-1]) if len(index) else 0)
        stop = int(index[ms + 1]) if ms + 1 < len(index) else self._length
        start, stop = min(max(start - 1, 0), self._length), min(stop + 1, self._length)
        if (
            start > 0
            and int(self._g()["t"][start - 1]) >= t_us
            or (stop < self._length and int(self._g()["t"][stop]) < t_us)
        ):
            t = self._g()["t"][()]  # an index that does not fit its times: search them all
            return int(np.searchsorted(t, t_us, side="left"))
        return start + int(np.searchsorted(self._g()["t"][start:stop], t_us, side="left"))

    def read_times(self, start: int, stop: int) -> np.ndarray:
        """int64 (stop - start,) times of rows ``start:stop``, µs."""
        return np.asarray(self._g()["t"][start:stop], np.int64)

    def read_rows(self, start: int, stop: int) -> Events:
        g = self._g()
        return Events.from_arrays(
            g["x"][start:stop],
            g["y"][start:stop],
            g["t"][start:stop],
            g["p"][start:stop],
            self.height,
            self.width,
            source=f"{self.name} rows {start}..{stop - 1}",
        )

    def read_window(self, t0_us: int, t1_us: int) -> Events:
        return self.read_rows(self.first_at_or_after(t0_us), self.first_at_or_after(t1_us))

    def read_newest(self, count: int, before_us: int) -> Events:
        stop = self.first_at_or_after(before_us)
        return self.read_rows(max(0, stop - int(count)), stop)


# -- sequences ----------------------------------------------------------------------------------------
class M3edSequence:
    """One M3ED sequence (the interface of :class:`~evstereo.data.benchmark.LabelledSequence`)."""

    def __init__(self, root: str | Path, split_dir: str, name: str):
        self.root, self.split_dir, self.name = Path(root), split_dir, name
        self.data_path, self.depth_path = data_path(self.root, name), depth_path(self.root, name)
        try:
            if not self.data_path.is_file():
                raise DatasetError(f"{self.data_path}: file not found")
            self.rectification = M3edRectification(self.data_path)
            self.height, self.width = self.rectification.height, self.rectification.width
            readers = [M3edEventReader(self.data_path, c, self.height, self.width) for c in CAMERAS]
            lookups = [
                RectifyLookup(self.rectification.maps[c], name=f"{self.data_path} ({c} rectification)")
                for c in CAMERAS
            ]
            how = (
                "none (calibration rectified already)"
                if self.rectification.identity
                else f"stereoRectify of {self.data_path}'s calib"
            )
            self.source = StereoEventSource(*readers, *lookups, rectification=how)
            timestamps = self._depth_times() if self.depth_path.is_file() else None
        except (DatasetError, EventsError, OSError) as exc:
            raise SequenceError(f"sequence {name!r}: {exc}", name) from None
        self.common_range = self.source.common_range
        self._has_gt = timestamps is not None
        if timestamps is None:
            timestamps = np.zeros(0, np.int64)
        frames = np.arange(len(timestamps), dtype=np.int64)
        has_events = timestamps > self.common_range[0]
        late = np.flatnonzero(timestamps > self.common_range[1] + LATE_TOLERANCE_US)
        timestamps, frames = (
            timestamps[: late[0]] if len(late) else timestamps,
            frames[: late[0]] if len(late) else frames,
        )
        has_events = has_events[: len(frames)]
        self.frames_without_events = int(np.count_nonzero(~has_events))
        self.timestamps, self.file_indices = timestamps[has_events], frames[has_events]
        self.fingerprint = {
            "events": [len(r) for r in readers],
            "common_range": list(self.common_range),
            "frames_sha256": hashlib.sha256(
                self.timestamps.tobytes() + self.file_indices.tobytes()
            ).hexdigest(),
            "focal_baseline": self.rectification.focal_baseline,
        }
        self.close()

    def _depth_times(self) -> np.ndarray:
        with h5py.File(self.depth_path, "r") as f:
            for field in (DEPTH_FIELD, DEPTH_TS_FIELD):
                if field not in f:
                    raise DatasetError(
                        f"{self.depth_path}: no dataset {field!r} (not an M3ED {DEPTH_SUFFIX}?)"
                    )
            shape, times = f[DEPTH_FIELD].shape, f[DEPTH_TS_FIELD][()]
        if len(shape) != 3 or shape[1:] != (self.height, self.width):
            raise DatasetError(
                f"{self.depth_path}: {DEPTH_FIELD} has shape {shape}, expected (F, {self.height}, {self.width})"
            )
        if times.shape != (shape[0],) or not np.isfinite(times).all():
            raise DatasetError(f"{self.depth_path}: {DEPTH_TS_FIELD} must be {shape[0]} finite times")
        times = np.round(times).astype(np.int64)
        backwards = np.flatnonzero(np.diff(times) <= 0)
        if len(backwards):
            i = int(backwards[0]) + 1
            raise DatasetError(
                f"{self.depth_path}: {DEPTH_TS_FIELD}: timestamps out of order: entry {i} ({times[i]}) follows {times[i - 1]}"
            )
        return times

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def has_ground_truth(self) -> bool:
        return self._has_gt

    @property
    def focal_baseline(self) -> float:
        return self.rectification.focal_baseline

    def disparity(self, index: int) -> np.ndarray:
        frame = int(self.file_indices[index])
        with h5py.File(self.depth_path, "r") as f:
            depth = f[DEPTH_FIELD][frame]
        try:
            return self.rectification.disparity(depth, f"{self.depth_path}: {DEPTH_FIELD}[{frame}]")
        except DatasetError as exc:
            raise SequenceError(f"sequence {self.name!r}: {exc}", self.name, self.depth_path) from None

    def representation(self, index: int, config: RepresentationConfig) -> FrameRepresentation:
        return self.source.representation(int(self.timestamps[index]), config)

    def close(self) -> None:
        self.source.close()


def open_recording(root: Path, split_dir: str, name: str) -> StereoEventSource:
    return M3edSequence(root, split_dir, name).source


# -- writing (synthetic M3ED-layout trees, tests) ----------------------------------------------------
def write_sequence(
    root: str | Path,
    name: str,
    events: dict[str, Events],
    timestamps_us: np.ndarray,
    disparities: np.ndarray,
    focal_px: float,
    baseline_m: float,
) -> None:
    """Write one already-rectified stereo sequence in M3ED's layout (zero distortion, no rotation)."""
    height, width = disparities.shape[1:]
    folder = Path(root) / name
    folder.mkdir(parents=True, exist_ok=True)
    lzf = {"compression": "lzf", "chunks": (CHUNK_EVENTS,), "maxshape": (None,)}
    with atomic_output(data_path(root, name)) as tmp:
        with h5py.File(tmp, "w") as f:
            for camera in CAMERAS:
                e, g = events[camera], f.create_group(EVENT_GROUP.format(camera=camera))
                for field, dtype in (("x", "u2"), ("y", "u2"), ("t", "i8"), ("p", "i1")):
                    values = getattr(e, field)
                    g.create_dataset(
                        field,
                        data=values.astype(dtype),
                        dtype=dtype,
                        **{**lzf, "chunks": (max(1, min(CHUNK_EVENTS, len(values))),)},
                    )
                ms = np.arange(0, int(e.t[-1]) // 1000) * 1000
                g.create_dataset("ms_map_idx", data=np.searchsorted(e.t, ms, side="left").astype(np.uint64))
                c = g.create_group("calib")
                c["camera_model"], c["distortion_model"] = "pinhole", "radtan"
                c["distortion_coeffs"] = np.zeros(4)
                c["intrinsics"] = np.array([focal_px, focal_px, (width - 1) / 2.0, (height - 1) / 2.0])
                c["resolution"] = np.array([width, height])
                transform = np.eye(4)
                if camera == "right":
                    transform[0, 3] = baseline_m
                c["T_to_prophesee_left"] = transform
    depth = np.stack([depth_from_disparity(d, focal_px * baseline_m, np.inf) for d in disparities])
    with atomic_output(depth_path(root, name)) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset(
                DEPTH_FIELD, data=depth, dtype="f4", chunks=(1, height, width), compression="lzf"
            )
            f.create_dataset(DEPTH_TS_FIELD, data=np.asarray(timestamps_us, np.float64))
            f.create_dataset(
                "ts_map_prophesee_left",
                data=np.searchsorted(events["left"].t, timestamps_us).astype(np.uint64),
            )
            f.attrs["cam_name"] = "/prophesee/left"


DATASET = StereoBenchmark(
    name="m3ed",
    title="M3ED",
    sensor_size=SENSOR_SIZE,
    split_names=SPLIT_NAMES,
    detect=detect,
    check_split=parse_split,
    split_sequence_names=split_sequence_names,
    open_sequence=M3edSequence,
    open_recording=open_recording,
)
