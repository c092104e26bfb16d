"""Latency of ``evstereo predict --follow`` on files growing at a recording's real rate: from the newest
event of a frame's window reaching the files to the frame's disparity PNG on disk.

The real Prophesee Gen3 640x480 recording of the real-data fixtures (96 ms, 5.4 million events per
second) is repeated end to end (each copy shifted by its length) to ``--seconds`` and written, as
EVT 2.0, into a left and a right ``.raw`` file (the same events in both: the network's cost does
not depend on what they show) in chunks of ``--chunk-ms``, each appended once the wall clock has
passed its last event, as a camera driver would. ``predict --follow`` runs in its own process, started
before the first event and given ``--warm-up-s`` to load the model (its ``--follow-idle`` is 3 s
longer, so that it waits for the first event). A frame at time ``t`` holds the
events before ``t``; its newest event reached the files with the chunk holding ``t - 1``, so its
latency is the PNG's modification time minus that chunk's write time. The frames of the first
``--skip`` seconds are left out (start-up); a mode slower than ``--rate`` falls behind and its
latency grows frame by frame, which the last frames' figure shows.

    python benchmarks/follow_latency.py [--model small-synthetic] [--rate 5] [--seconds 6] [--fast] [--thin 4]

``--thin N`` keeps every N-th event, for a camera that fires less than this recording's 5.4
million events per second.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from common import machine_description, shared_data_dir
from evstereo.events import Events, read_evt2

RECORDING = shared_data_dir() / "real_gen3_vga" / "recording.evt2.raw"
HEADER = b"% evt 2.0\n% geometry 640x480\n% end\n"
TIME_HIGH = 0x8


def evt2_words(events: Events) -> np.ndarray:
    """EVT 2.0 words (uint32) of ``events``: a time-high word wherever ``t >> 6`` changes, then the
    CD events (polarity in the type field, the low 6 bits of ``t``, x and y)."""
    t = events.t.astype(np.int64)
    high = t >> 6
    starts = np.flatnonzero(np.r_[True, high[1:] != high[:-1]])
    cd = (
        (events.p.astype(np.uint32) << 28)
        | ((t & 0x3F).astype(np.uint32) << 22)
        | (events.x.astype(np.uint32) << 11)
        | events.y.astype(np.uint32)
    )
    marks = (np.uint32(TIME_HIGH) << 28) | (high[starts] & 0x0FFFFFFF).astype(np.uint32)
    return np.insert(cd, starts, marks)


def repeated(events: Events, seconds: float, thin: int = 1) -> Events:
    """``events`` (every ``thin``-th of them) repeated end to end over ``seconds``, each copy shifted
    by the recording's length."""
    events = Events.unchecked(
        events.x[::thin], events.y[::thin], events.t[::thin], events.p[::thin], events.height, events.width
    )
    span = int(events.t[-1] - events.t[0]) + 1
    copies = int(np.ceil(seconds * 1e6 / span))
    shifts = np.repeat(np.arange(copies, dtype=np.int64) * span, len(events))
    tile = lambda a: np.tile(a, copies)  # noqa: E731
    return Events.unchecked(
        tile(events.x), tile(events.y), tile(events.t) + shifts, tile(events.p), events.height, events.width
    )


def write_live(paths: list[Path], events: Events, chunk_us: int, written: list[tuple[int, float]]) -> None:
    """Append ``events`` to every file of ``paths`` chunk by chunk at the recording's pace, noting
    (the chunk's end time in us, the wall time it was written)."""
    first = int(events.t[0])
    start = time.time()
    edges = np.arange(first, int(events.t[-1]) + chunk_us + 1, chunk_us)
    bounds = np.searchsorted(events.t, edges)
    files = [open(path, "ab") for path in paths]  # noqa: SIM115
    try:
        for end_us, lo, hi in zip(edges[1:], bounds[:-1], bounds[1:]):
            due = start + (end_us - first) / 1e6
            time.sleep(max(0.0, due - time.time()))
            data = evt2_words(events[lo:hi]).tobytes()
            for file in files:
                file.write(data)
                file.flush()
            written.append((int(end_us), time.time()))
    finally:
        for file in files:
            file.close()


def latencies(out: Path, written: list[tuple[int, float]], skip_us: int) -> list[float]:
    """Seconds from the write of each frame's newest event to its PNG, for frames after ``skip_us``."""
    ends = np.array([end for end, _ in written])
    walls = [wall for _, wall in written]
    first = written[0][0] - (written[1][0] - written[0][0])
    lines = (out / "timestamps.csv").read_text().splitlines()
    result = []
    for line in lines[1:]:  # "# index, timestamp_us", then a row per frame
        index, timestamp = (int(field) for field in line.split(","))
        if timestamp - first < skip_us:
            continue
        chunk = int(np.searchsorted(ends, timestamp - 1, side="right"))
        png = out / "disparity" / f"{index:06d}.png"
        result.append(os.stat(png).st_mtime - walls[min(chunk, len(walls) - 1)])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="small-synthetic")
    parser.add_argument("--rate", type=float, default=5.0, help="frames per second of --follow")
    parser.add_argument("--seconds", type=float, default=6.0, help="length of the live recording")
    parser.add_argument("--chunk-ms", type=float, default=5.0)
    parser.add_argument("--warm-up-s", type=float, default=8.0)
    parser.add_argument("--skip", type=float, default=1.0, help="seconds of frames left out at the start")
    parser.add_argument("--fast", action="store_true", help="predict --follow --fast")
    parser.add_argument(
        "--thin", type=int, default=1, help="keep every N-th event (the recording has 5.4 million per second)"
    )
    args = parser.parse_args()
    if not RECORDING.is_file():
        raise SystemExit(f"{RECORDING} is missing (set EVSTEREO_SHARED_DATA)")
    print(machine_description())
    events = repeated(read_evt2(RECORDING), args.seconds, args.thin)
    mode = "fast" if args.fast else "exact"
    print(
        f"{args.model}, {mode} mode, --rate {args.rate:g}, {len(events)} events over {args.seconds:g} s per camera"
    )
    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / f"{camera}.raw" for camera in ("left", "right")]
        for path in paths:
            path.write_bytes(HEADER)
        out = Path(tmp) / "out"
        command = [sys.executable, "-m", "evstereo", "predict", args.model, *map(str, paths), "--follow"]
        command += [
            "--out",
            str(out),
            "--rate",
            str(args.rate),
            "--follow-idle",
            f"{args.warm_up_s + 3:g}",
        ] + ["--fast"] * args.fast
        follower = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        time.sleep(args.warm_up_s)
        written: list[tuple[int, float]] = []
        writer = threading.Thread(target=write_live, args=(paths, events, int(args.chunk_ms * 1000), written))
        writer.start()
        writer.join()
        _, stderr = follower.communicate()
        if follower.returncode != 0:
            raise SystemExit(f"predict --follow failed:\n{stderr}")
        seconds = latencies(out, written, int(args.skip * 1e6))
    if not seconds:
        raise SystemExit("no frame after the start-up: give more --seconds")
    tail = seconds[-max(1, len(seconds) // 4) :]
    print(
        f"latency over {len(seconds)} frames: median {statistics.median(seconds):.3f} s, "
        f"95th percentile {np.percentile(seconds, 95):.3f} s, last quarter's median {statistics.median(tail):.3f} s"
    )


if __name__ == "__main__":
    main()
