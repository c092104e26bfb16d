"""``evstereo info FILE...``: what an event file holds; an MVSEC or M3ED data file holding both
cameras is summed up per camera (``--camera`` picks one)."""

from __future__ import annotations

import argparse

from evstereo.data.recording_files import CAMERAS, benchmark_of_file, summarize_benchmark_file
from evstereo.events import summarize_event_file

HELP = "print what an event file holds (count, duration, resolution, event rate)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help="DSEC events.h5, Prophesee .raw, .npz, or an MVSEC *_data.hdf5 / M3ED *_data.h5 (both cameras)",
    )
    parser.add_argument(
        "--camera",
        choices=CAMERAS,
        help="of an MVSEC or M3ED file, only this camera (default: both)",
    )


def run(args: argparse.Namespace) -> int:
    cameras = CAMERAS if args.camera is None else (args.camera,)
    summaries = []
    for path in args.files:
        if benchmark_of_file(path) is not None:
            summaries += summarize_benchmark_file(path, cameras)
        else:
            summaries.append(summarize_event_file(path))
    for i, summary in enumerate(summaries):
        if i:
            print()
        print("\n".join(summary.lines()))
    return 0
