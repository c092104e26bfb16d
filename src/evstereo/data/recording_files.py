"""A benchmark's event file as one recording: an MVSEC ``<scene>N_data.hdf5`` or an M3ED
``<seq>_data.h5`` holds both cameras, so ``predict`` and ``info`` take that one file.

* MVSEC: the events of ``davis/left`` and ``davis/right``, rectified by the x/y maps of the scene's
  calibration (``--calibration`` names the ``<scene>_calib.zip`` or its unpacked folder; by default
  the one beside the file, where MVSEC's download puts it); depth from its ``f * b``.
* M3ED: the events of ``prophesee/left`` and ``prophesee/right``, rectified from the calibration the
  file stores (``stereoRectify``, :class:`~evstereo.data.m3ed.M3edRectification`); depth from its
  rectified ``f * b``.

A file is told apart by its groups, not its name; anything else (a DSEC ``events.h5``, ``.raw``,
``.npz``) is left to :mod:`evstereo.events`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from evstereo.data import m3ed, mvsec
from evstereo.data.errors import DatasetError
from evstereo.data.rectification import RectifyLookup
from evstereo.data.source import StereoEventSource
from evstereo.events.files import EventFileSummary

MVSEC, M3ED = "mvsec", "m3ed"
#: The dataset that marks a file as each benchmark's event file.
MARKERS = {
    MVSEC: mvsec.EVENTS_FIELD.format(camera="left"),
    M3ED: f"{m3ed.EVENT_GROUP.format(camera='left')}/t",
}
CAMERAS = ("left", "right")
#: Timestamps read at a time when ``info`` checks a camera's order.
SORT_CHECK_CHUNK = 1 << 22


def benchmark_of_file(path: str | os.PathLike) -> str | None:
    """``"mvsec"`` or ``"m3ed"`` when ``path`` is an HDF5 file holding that data set's events, else
    None (also for a file that is not HDF5 or cannot be opened: its own reader then says why)."""
    path = Path(path)
    if path.suffix.lower() not in (".h5", ".hdf5") or not path.is_file():
        return None
    try:
        with h5py.File(path, "r") as f:
            for name, marker in MARKERS.items():
                if marker in f:
                    return name
    except OSError:
        return None
    return None


@dataclass
class BenchmarkRecording:
    """Both cameras of one benchmark file, rectified.

    Attributes:
        dataset: ``"mvsec"`` or ``"m3ed"``.
        source: the rectified stereo events.
        focal_baseline: f * b of the rectified pair, pixel metres (depth = f * b / disparity).
    """

    dataset: str
    source: StereoEventSource
    focal_baseline: float


def open_benchmark_recording(
    path: str | os.PathLike, calibration: str | os.PathLike | None = None
) -> BenchmarkRecording:
    """The recording of an MVSEC or M3ED event file (:func:`benchmark_of_file` must have named it).

    Args:
        path: the ``_data.hdf5`` / ``_data.h5``.
        calibration: MVSEC only: the scene's ``<scene>_calib.zip`` (or folder); default: the one
            beside ``path``.

    Raises:
        DatasetError: naming the file and the field: a calibration missing or given to an M3ED file
            (which holds its own), a group missing, cameras that do not overlap in time.
    """
    path = Path(path)
    dataset = benchmark_of_file(path)
    if dataset == MVSEC:
        return _open_mvsec(path, calibration)
    if dataset == M3ED:
        if calibration is not None:
            raise DatasetError(
                f"--calibration {calibration}: {path} is an M3ED file, which holds its own calibration "
                "(prophesee/*/calib); give no --calibration"
            )
        return _open_m3ed(path)
    raise DatasetError(f"{path}: not an MVSEC or M3ED event file (no {' or '.join(MARKERS.values())})")


def _mvsec_scene(path: Path, calibration: Path | None) -> str:
    """The scene of an MVSEC data file: from its name (``indoor_flying1_data.hdf5``), else from the
    calibration's (``indoor_flying_calib.zip``)."""
    name = path.name[: -len(mvsec.DATA_SUFFIX)] if path.name.endswith(mvsec.DATA_SUFFIX) else ""
    parsed = mvsec.parse_sequence_name(name)
    if parsed is not None:
        return parsed[0]
    stem = calibration.name if calibration is not None else ""
    for suffix in (mvsec.CALIB_SUFFIX, mvsec.CALIB_SUFFIX[: -len(".zip")]):
        if stem.endswith(suffix) and len(stem) > len(suffix):
            return stem[: -len(suffix)]
    raise DatasetError(
        f"{path}: the scene is unknown: name the file <scene>N{mvsec.DATA_SUFFIX} as MVSEC does, or give "
        f"--calibration <scene>{mvsec.CALIB_SUFFIX}"
    )


def _open_mvsec(path: Path, calibration: str | os.PathLike | None) -> BenchmarkRecording:
    given = None if calibration is None else Path(calibration)
    scene = _mvsec_scene(path, given)
    where = given if given is not None else mvsec.calibration_path(path.parent.parent, scene)
    if given is None and not where.exists():
        raise DatasetError(
            f"{path}: no calibration beside it ({where} not found); give the scene's "
            f"--calibration {scene}{mvsec.CALIB_SUFFIX}"
        )
    calib = mvsec.MvsecCalibration(where, scene)
    height, width = calib.maps["left"].shape[:2]
    readers = [mvsec.MvsecEventReader(path, camera, height, width) for camera in CAMERAS]
    lookups = [RectifyLookup(calib.maps[c], name=f"{calib.path} ({c} maps)") for c in CAMERAS]
    source = _stereo_source(path, readers, lookups, f"x/y maps of {calib.path}")
    return BenchmarkRecording(MVSEC, source, calib.focal_baseline)


def _open_m3ed(path: Path) -> BenchmarkRecording:
    rectification = m3ed.M3edRectification(path)
    height, width = rectification.height, rectification.width
    readers = [m3ed.M3edEventReader(path, camera, height, width) for camera in CAMERAS]
    lookups = [RectifyLookup(rectification.maps[c], name=f"{path} ({c} rectification)") for c in CAMERAS]
    how = (
        "none (calibration rectified already)"
        if rectification.identity
        else f"stereoRectify of {path}'s calib"
    )
    source = _stereo_source(path, readers, lookups, how)
    return BenchmarkRecording(M3ED, source, rectification.focal_baseline)


def _stereo_source(path: Path, readers: list, lookups: list, how: str) -> StereoEventSource:
    for reader in readers:
        if not len(reader):
            raise DatasetError(f"{reader.name}: holds no events")
    try:
        return StereoEventSource(*readers, *lookups, rectification=how)
    except ValueError as exc:
        raise DatasetError(f"{path}: {exc}") from None


def summarize_benchmark_file(
    path: str | os.PathLike, cameras: tuple[str, ...] = CAMERAS
) -> list[EventFileSummary]:
    """One summary per camera of an MVSEC or M3ED event file, every timestamp checked in order.

    The resolution is the raw sensor's: for MVSEC (whose files do not store it) the size of the
    calibration's maps beside the file, else the DAVIS 346's; M3ED's ``calib/resolution``. The ON fraction is not computed (None), as for DSEC files.

    Raises:
        DatasetError: not such a file, a camera's group missing, or timestamps out of order (naming
            the row).
    """
    path = Path(path)
    dataset = benchmark_of_file(path)
    if dataset is None:
        raise DatasetError(f"{path}: not an MVSEC or M3ED event file (no {' or '.join(MARKERS.values())})")
    summaries = []
    for camera in cameras:
        if dataset == MVSEC:
            reader = mvsec.MvsecEventReader(path, camera, *_mvsec_sensor_size(path))
            kind = f"MVSEC {reader.field}"
        else:
            width, height = (int(v) for v in m3ed.read_calib(path, camera)["resolution"])
            reader = m3ed.M3edEventReader(path, camera, height, width)
            kind = f"M3ED {reader.group}"
        try:
            first, last = _check_sorted(reader) if len(reader) else (0, 0)
        finally:
            reader.close()
        summaries.append(
            EventFileSummary(str(path), kind, len(reader), first, last, reader.height, reader.width, None)
        )
    return summaries


def _mvsec_sensor_size(path: Path) -> tuple[int, int]:
    """(H, W) of the rectify maps beside an MVSEC file, else the DAVIS 346's."""
    try:
        scene = _mvsec_scene(path, None)
        return (
            mvsec.MvsecCalibration(mvsec.calibration_path(path.parent.parent, scene), scene)
            .maps["left"]
            .shape[:2]
        )
    except DatasetError:
        return mvsec.SENSOR_SIZE


def _check_sorted(reader) -> tuple[int, int]:
    """(first, last) µs of ``reader``'s events, after reading every timestamp in chunks.

    Raises:
        DatasetError: at the first timestamp that goes back in time.
    """
    previous = None
    first = None
    for start in range(0, len(reader), SORT_CHECK_CHUNK):
        t = reader.read_times(start, min(start + SORT_CHECK_CHUNK, len(reader)))
        joined = t if previous is None else np.concatenate([[previous], t])
        back = np.flatnonzero(np.diff(joined) < 0)
        if len(back):
            row = start + int(back[0]) + (0 if previous is None else -1) + 1
            raise DatasetError(
                f"{reader.name}: timestamps out of order: row {row} ({int(joined[back[0] + 1])} us) comes "
                f"after {int(joined[back[0]])} us"
            )
        first = int(t[0]) if first is None else first
        previous = int(t[-1])
    return first, previous
