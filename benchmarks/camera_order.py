"""How well the camera-order check (``evstereo.inference.camera_order``) tells a pair given the right
way from one given the other way round: on every sequence of a data set in the DSEC layout, at
``--frames`` times spread over it, the evidence with the cameras as the layout says and swapped,
how often each is said to look swapped, and what one check costs. With ``--real-size``, also the
cost at 480x640 on the real Gen3 recording given as both cameras (``../shared/data``).

    python benchmarks/camera_order.py --data data/demo [--split test] [--frames 3] [--real-size]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from common import machine_description
from evstereo.data.config import RepresentationConfig
from evstereo.data.layout import events_path
from evstereo.data.source import StereoEventSource
from evstereo.inference.camera_order import camera_order_evidence

REPRESENTATION = RepresentationConfig(window="count", events_per_pixel=1.085)
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def times_over(source: StereoEventSource, frames: int) -> list[int]:
    first, last = source.common_range
    return [int(first + f * (last - first)) for f in np.linspace(0.1, 0.9, frames)]


def sequence_rows(sequence: Path, frames: int) -> tuple[list[str], dict[str, int]]:
    cells, warned = [], {"right order": 0, "swapped": 0}
    for order, name in ((("left", "right"), "right order"), (("right", "left"), "swapped")):
        source = StereoEventSource.from_files(*(events_path(sequence, camera) for camera in order))
        for timestamp in times_over(source, frames):
            evidence = camera_order_evidence(source, timestamp, REPRESENTATION)
            warned[name] += evidence.cameras_look_swapped
            cells.append(f"{evidence.as_given}/{evidence.cameras_swapped}")
    return cells, warned


def real_size_seconds(repeats: int = 3) -> float:
    recording = SHARED / "real_gen3_vga" / "events.h5"
    with tempfile.TemporaryDirectory() as folder:
        copy = Path(folder) / "events.h5"
        shutil.copy(recording, copy)
        source = StereoEventSource.from_files(recording, copy)
        timestamp = sum(source.common_range) // 2
        camera_order_evidence(source, timestamp, REPRESENTATION)
        start = time.perf_counter()
        for _ in range(repeats):
            camera_order_evidence(source, timestamp, REPRESENTATION)
        return (time.perf_counter() - start) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="a data set in the DSEC layout")
    parser.add_argument("--split", default="test")
    parser.add_argument("--frames", type=int, default=3)
    parser.add_argument("--real-size", action="store_true")
    args = parser.parse_args()
    print(machine_description())
    print(f"matches (as given / mirrored) at {args.frames} frames, right order then swapped")
    totals = {"right order": 0, "swapped": 0}
    sequences = sorted(p for p in (Path(args.data) / args.split).iterdir() if p.is_dir())
    start = time.perf_counter()
    for sequence in sequences:
        cells, warned = sequence_rows(sequence, args.frames)
        totals = {k: totals[k] + warned[k] for k in totals}
        print(f"  {sequence.name:<26} {' '.join(cells)}")
    checks = 2 * args.frames * len(sequences)
    seconds = (time.perf_counter() - start) / checks
    print(
        f"said to look swapped: {totals['swapped']} of {checks // 2} swapped frames, "
        f"{totals['right order']} of {checks // 2} in the right order; {seconds:.3f} s per check"
    )
    if args.real_size:
        print(f"one check at 480x640 (real Gen3 recording as both cameras): {real_size_seconds():.3f} s")


if __name__ == "__main__":
    main()
