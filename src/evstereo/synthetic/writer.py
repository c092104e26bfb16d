"""Write one simulated sequence in the DSEC layout (:mod:`evstereo.data.layout` names its files).

The rectify maps are the identity (the synthetic cameras are already rectified), the calibration
describes the rig, map ``k`` is file index ``2 k``, and test sequences also get their ``<seq>.csv``.
``t_offset`` is the time of the first disparity map; every event comes after it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from evstereo.data import layout
from evstereo.data.layout import CAMERAS
from evstereo.disparity_io import write_disparity_png
from evstereo.events import identity_rectify_map, write_dsec_events, write_rectify_map
from evstereo.io_utils import atomic_write_text
from evstereo.synthetic.rig import StereoRig, cam_to_cam_yaml
from evstereo.synthetic.sequence import SequenceData


def evaluation_csv_rows(gt_timestamps_us: np.ndarray, stride: int) -> list[tuple[int, int]]:
    """``(timestamp_us, file_index)`` of every ``stride``-th map after the first (which has no events)."""
    return [
        (int(gt_timestamps_us[i]), layout.file_index(i)) for i in range(stride, len(gt_timestamps_us), stride)
    ]


def write_sequence(
    sequence_dir: str | os.PathLike,
    data: SequenceData,
    rig: StereoRig,
    test_csv_stride: int | None = None,
) -> Path:
    """Write ``data`` under ``sequence_dir``; with ``test_csv_stride`` also the test ``<seq>.csv``."""
    sequence_dir = Path(sequence_dir)
    t_offset = int(data.gt_timestamps_us[0])
    identity = identity_rectify_map(rig.height, rig.width)
    for camera in CAMERAS:
        write_dsec_events(layout.events_path(sequence_dir, camera), data.events[camera], t_offset=t_offset)
        write_rectify_map(layout.rectify_map_path(sequence_dir, camera), identity)
    for number, disparity in enumerate(data.disparity):
        write_disparity_png(layout.disparity_path(sequence_dir, layout.file_index(number)), disparity)
    timestamps = "".join(f"{int(t)}\n" for t in data.gt_timestamps_us)
    atomic_write_text(layout.timestamps_path(sequence_dir), timestamps)
    atomic_write_text(layout.calibration_path(sequence_dir), cam_to_cam_yaml(rig))
    if test_csv_stride is not None:
        rows = evaluation_csv_rows(data.gt_timestamps_us, test_csv_stride)
        atomic_write_text(layout.test_csv_path(sequence_dir), layout.test_csv_text(rows))
    return sequence_dir
