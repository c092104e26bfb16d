"""A synthetic DSEC-layout tree written again in another benchmark's layout (``synth --layout``).

The events, rectify maps and disparity of every sequence are the generator's (read back from the
DSEC tree it wrote); each benchmark module's writer lays them out as that benchmark's files do, so
that the whole path (``train``, ``evaluate``, ``preprocess``, ``adapt``) can be tried on a
sequence of MVSEC's or M3ED's layout without downloading them. Sequence names follow the target's
conventions: MVSEC ``indoor_flying1``, ``indoor_flying2``, ... (the train sequences first, then the
test ones, in name order), M3ED ``synth_<family>_<split>_<i>`` as generated.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from evstereo.calibration import StereoCalibration
from evstereo.data import layout, m3ed, mvsec
from evstereo.data.dsec import sequence_names
from evstereo.disparity_io import read_disparity_png
from evstereo.errors import InvalidArgumentError
from evstereo.events import DsecEventReader, load_rectify_map

LAYOUTS = ("dsec", "mvsec", "m3ed")


def dsec_sequences(root: Path) -> list[tuple[str, str]]:
    """``(split folder, name)`` of every sequence of a DSEC-layout tree, train first."""
    return [(split, name) for split in layout.SPLIT_FOLDERS for name in sequence_names(root, split)]


def read_dsec_sequence(root: Path, split: str, name: str) -> dict:
    """A synthetic DSEC-layout sequence in memory: events, maps, every disparity map and its time, the rig."""
    directory = layout.sequence_path(root, split, name)
    maps = {camera: load_rectify_map(layout.rectify_map_path(directory, camera)) for camera in layout.CAMERAS}
    height, width = maps["left"].shape[:2]
    events = {}
    for camera in layout.CAMERAS:
        with DsecEventReader(layout.events_path(directory, camera), height, width) as reader:
            first, last = reader.time_range()
            events[camera] = reader.read_window(first, last + 1)
    times = np.loadtxt(layout.timestamps_path(directory), dtype=np.int64, ndmin=1)
    disparity = np.stack(
        [
            read_disparity_png(layout.disparity_path(directory, layout.file_index(i)), (height, width))
            for i in range(len(times))
        ]
    )
    calibration = StereoCalibration.from_dsec_yaml(layout.calibration_path(directory))
    return {
        "events": events,
        "maps": maps,
        "timestamps_us": times,
        "disparity": disparity,
        "focal_px": calibration.focal_px,
        "baseline_m": calibration.baseline_m,
    }


def convert_tree(dsec_root: str | os.PathLike, out: str | os.PathLike, target: str) -> Path:
    """Write the DSEC-layout tree ``dsec_root`` in ``target``'s layout under ``out`` (created).

    Returns the names given, ``{dsec name: target name}``, in :func:`write_names`' order.
    """
    if target not in LAYOUTS[1:]:
        raise InvalidArgumentError(f"layout must be one of {', '.join(LAYOUTS)}, got {target!r}")
    dsec_root, out = Path(dsec_root), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for (split, name), new_name in write_names(dsec_root, target).items():
        data = read_dsec_sequence(dsec_root, split, name)
        events, times, disparity = data["events"], data["timestamps_us"], data["disparity"]
        if target == "mvsec":
            mvsec.write_sequence(
                out, new_name, events, times, disparity, data["maps"], data["focal_px"], data["baseline_m"]
            )
        else:
            m3ed.write_sequence(out, new_name, events, times, disparity, data["focal_px"], data["baseline_m"])
    return out


def write_names(dsec_root: Path, target: str) -> dict[tuple[str, str], str]:
    """``{(split folder, DSEC name): name in target}`` for every sequence of the tree."""
    sequences = dsec_sequences(Path(dsec_root))
    if target == "m3ed":
        return {key: key[1] for key in sequences}
    return {key: f"{mvsec.PROTOCOL_SCENE}{i}" for i, key in enumerate(sequences, start=1)}
