"""Benchmark: ``evstereo predict`` end to end at 480x640, stage by stage.

Runs the stages of one predicted frame as ``predict_recording`` runs them, each timed on its own
(median over the frames after a warm-up frame), then ``predict_recording`` itself over the same
frames (steady seconds per frame: its wall time minus the time to load the model and open the
files, divided by the frames, after a warm-up call) and prints both with the machine. Input: the real Prophesee Gen3
640x480 recording of the real-data fixtures (``$EVSTEREO_SHARED_DATA``, by default
``../shared/data`` beside the repository) as the left and as the right camera (the network's cost
does not depend on what the events show), rectified with the DSEC maps there, depth from the DSEC
calibration there:

    python benchmarks/bench_predict.py [--model small-synthetic] [--frames 8] [--threads 2] \
        [--precision fp32 bf16] [--compile] [--allocator keep|default]

``--allocator keep`` (the default) sets glibc's allocator as ``evstereo predict`` does
(:func:`evstereo.inference.allocator.keep_freed_memory`); ``default`` leaves it as it is, for comparison.
``--compile`` adds a run of the float32 network through ``torch.compile`` (stages only: every
``predict_recording`` call would compile again).

``--fast`` adds the fast mode (``predict --fast``: the network at half the frame's height and width,
:mod:`evstereo.inference.fast_mode`) after each precision's exact mode, stages and end to end.

``--profile`` prints instead where the network's time goes at 480x640 (``network_profile.py``:
milliseconds, GFLOP and GFLOP/s per stage beside the machine's own matmul GFLOP/s), for the exact
mode and, with ``--fast``, the fast mode's 240x320:

    python benchmarks/bench_predict.py --profile [--fast] [--threads 2]

``--startup`` times what comes before the first frame, each in a fresh process: importing the
package, loading the model, opening the files and predicting the first frame (which compiles the
numba kernels, or loads them from the cache), once with an empty private numba cache (cold) and
then twice with the cache the first run filled (warm):

    python benchmarks/bench_predict.py --startup [--fast]

``--compare REV`` times ``predict_recording`` end to end (float32) of this checkout against git
revision ``REV`` instead: ``REV`` is exported with ``git archive`` and each round runs one process
per revision, alternately (the order flips every round), each importing its own ``evstereo`` and
setting the allocator as its own ``evstereo predict`` does; prints the rounds, the medians and the
median of the per-round ratios:

    python benchmarks/bench_predict.py --compare f843ed8 [--rounds 3] [--frames 6] [--threads 2] [--fast]

With ``--fast`` each round also runs this checkout's fast mode (and its ratio to ``REV``'s exact mode
is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from common import export_revision, machine_description, shared_data_dir
from evstereo.data.representation import CAMERAS
from evstereo.data.source import StereoEventSource
from evstereo.disparity_io import read_disparity_png
from evstereo.events import mes_and_motion
from evstereo.inference.allocator import keep_freed_memory
from evstereo.inference.fast_mode import (
    internal_network_input,
    internal_size,
    internal_window,
    to_frame_disparity,
)
from evstereo.inference.predict import PredictOptions, predict_recording, write_frame
from evstereo.inference.predictor import PRECISIONS, Predictor, PredictorOptions, frame_disparity
from evstereo.models.example_input import random_batch
from evstereo.models.pretrained import shipped_names, shipped_path
from network_profile import profile_table

SHARED = shared_data_dir()
RECORDING = SHARED / "real_gen3_vga" / "events.h5"
MAPS = tuple(SHARED / "dsec_calibration" / f"rectify_map_{side}.h5" for side in ("left", "right"))
CALIBRATION = SHARED / "dsec_calibration" / "cam_to_cam.yaml"


def frame_times(source: StereoEventSource, frames: int) -> list[int]:
    """``frames + 1`` timestamps spread over the recording's second half (whole windows)."""
    first, last = source.common_range
    start = first + (last - first) // 2
    step = (last - start) // (frames + 1)
    return [start + step * (k + 1) for k in range(frames + 1)]


def stage_times(
    checkpoint: str, timestamps: list[int], precision: str, compiled: bool, folder: Path, fast: bool = False
) -> tuple[dict[str, list[float]], list[np.ndarray]]:
    """Seconds per stage and frame (both cameras; the first frame, the warm-up, dropped) and the disparities."""
    options = PredictorOptions(
        checkpoint,
        rectify_maps=MAPS,
        calibration=CALIBRATION,
        precision=precision,
        compiled=compiled,
        fast=fast,
    )
    predictor = Predictor(options)
    model, rep, calibration = predictor.model, predictor.representation, predictor.calibration
    source = predictor.open_recording(RECORDING, RECORDING)
    times: dict[str, list[float]] = defaultdict(lambda: [0.0] * len(timestamps))
    disparities = []
    index = 0

    def timed(stage, fn, *args):
        """``fn(*args)``, its time added to ``stage`` of frame ``index`` (both cameras together)."""
        start = time.perf_counter()
        result = fn(*args)
        times[stage][index] += time.perf_counter() - start
        return result

    with torch.no_grad():
        for index, timestamp in enumerate(timestamps):  # timed() reads index
            if fast:
                disparity = fast_frame(timed, source, model, rep, timestamp)
                disparities.append(disparity)
                depth = timed("depth", calibration.depth_from_disparity, disparity)
                timed(
                    "write PNGs + depth",
                    write_frame,
                    folder,
                    index,
                    disparity,
                    depth,
                    predictor.max_disparity,
                )
                continue
            raw = timed("read events (h5, Blosc) + clip", source.raw_windows, timestamp, rep)
            rectified = [
                timed("rectify", lookup.apply, events) for lookup, events in zip(source.lookups.values(), raw)
            ]
            maps = [
                timed(
                    "MES + motion map",
                    mes_and_motion,
                    e,
                    source.height,
                    source.width,
                    rep.num_channels,
                    None,
                    rep.tau_us,
                )
                for e in rectified
            ]
            batch = {}
            for camera, (mes, motion) in zip(CAMERAS, maps):
                batch[f"{camera}_mes"] = torch.from_numpy(mes)[None]
                batch[f"{camera}_motion"] = torch.from_numpy(motion)[None]
            disparity = timed("network", frame_disparity, model, batch, "benchmark")
            disparities.append(disparity)
            depth = timed("depth", calibration.depth_from_disparity, disparity)
            timed("write PNGs + depth", write_frame, folder, index, disparity, depth, predictor.max_disparity)
    source.close()
    return {stage: values[1:] for stage, values in times.items()}, disparities


def fast_frame(timed, source: StereoEventSource, model, rep, timestamp: int) -> np.ndarray:
    """The fast mode's disparity of one frame, its stages timed as :meth:`Predictor.predict` runs them."""
    height, width = internal_size(source.height, source.width)
    window = internal_window(rep, height, width)
    raw = timed("read events (h5, Blosc) + clip", source.raw_windows, timestamp, window)
    rectified = [
        timed("rectify", lookup.apply, events) for lookup, events in zip(source.lookups.values(), raw)
    ]
    batch = timed(
        "MES + motion map (half size)", internal_network_input, tuple(rectified), window, height, width, "cpu"
    )
    small = timed("network (half size)", frame_disparity, model, batch, "benchmark")
    return timed("resize disparity", to_frame_disparity, small, source.height, source.width)


def end_to_end(
    checkpoint: str, timestamps: list[int], precision: str, folder: Path, fast: bool = False
) -> tuple[float, float]:
    """(seconds per frame of ``predict_recording`` over ``timestamps[1:]``, its one-off start-up)."""
    predictor = PredictorOptions(
        checkpoint, rectify_maps=MAPS, calibration=CALIBRATION, precision=precision, fast=fast
    )

    def predict(times: list[int]) -> None:
        predict_recording(PredictOptions(predictor, RECORDING, RECORDING, folder, tuple(times), force=True))

    predict(timestamps[:1])  # warm-up
    start = time.perf_counter()
    predict(timestamps[:1])
    one_frame = time.perf_counter() - start
    start = time.perf_counter()
    predict(timestamps)
    all_frames = time.perf_counter() - start
    per_frame = (all_frames - one_frame) / (len(timestamps) - 1)
    return per_frame, one_frame - per_frame


#: One end-to-end measurement in a process of its own (argv: checkpoint, threads, timestamps as JSON).
END_TO_END_WORKER = """
import json, sys, tempfile, time
from pathlib import Path
import torch
try:
    from evstereo.inference.allocator import keep_freed_memory
    keep_freed_memory()
except ImportError:
    pass
from evstereo.inference.predict import predict_recording
checkpoint, threads, timestamps, recording, maps, calibration, fast = sys.argv[1:8]  # argv[8]: the output folder
torch.set_num_threads(int(threads))
timestamps = json.loads(timestamps)
maps = tuple(json.loads(maps))
try:  # a revision with the Predictor's options
    from evstereo.inference.predict import PredictOptions
    from evstereo.inference.predictor import PredictorOptions
    fast = {"fast": True} if fast == "1" else {}
    options = PredictorOptions(checkpoint, rectify_maps=maps, calibration=calibration, **fast)
    def predict(out, times):
        predict_recording(PredictOptions(options, recording, recording, out, tuple(times), force=True))
except ImportError:  # an earlier one: predict_recording's parameters
    def predict(out, times):
        predict_recording(checkpoint, recording, recording, out, timestamps=times, rectify_maps=maps,
                          calibration_path=calibration, force=True)
out = sys.argv[8]
predict(out, timestamps[:1])  # compile
start = time.perf_counter()
predict(out, timestamps[:1])
one = time.perf_counter() - start
start = time.perf_counter()
predict(out, timestamps)
print((time.perf_counter() - start - one) / (len(timestamps) - 1))
"""


#: Start-up of a process (argv: checkpoint, recording, maps as JSON, calibration, fast): prints the
#: seconds of the imports, of building the Predictor and opening the files, and of the first frame.
STARTUP_WORKER = """
import json, sys, time
start = time.perf_counter()
import torch
from evstereo.inference.allocator import keep_freed_memory
from evstereo.inference.predictor import Predictor, PredictorOptions
imported = time.perf_counter()
keep_freed_memory()
checkpoint, recording, maps, calibration, fast = sys.argv[1:6]
options = PredictorOptions(checkpoint, rectify_maps=tuple(json.loads(maps)), calibration=calibration, fast=fast == "1")
predictor = Predictor(options)
source = predictor.open_recording(recording, recording)
loaded = time.perf_counter()
first, last = source.common_range
with torch.no_grad():
    predictor.predict(source, last, "first frame")
done = time.perf_counter()
print(json.dumps({"import": imported - start, "load": loaded - imported, "first_frame": done - loaded}))
"""


def startup(checkpoint: str, threads: int, fast: bool) -> None:
    """Start-up seconds with a cold then a warm numba cache (see the module doc)."""
    arguments = [checkpoint, str(RECORDING), json.dumps([str(m) for m in MAPS]), str(CALIBRATION), "01"[fast]]
    with tempfile.TemporaryDirectory() as cache:
        for run in ("cold", "warm", "warm"):
            env = {**os.environ, "NUMBA_CACHE_DIR": cache, "EVSTEREO_NUM_THREADS": str(threads)}
            start = time.perf_counter()
            result = subprocess.run(
                [sys.executable, "-c", STARTUP_WORKER, *arguments],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            wall = time.perf_counter() - start
            parts = json.loads(result.stdout.splitlines()[-1])
            print(
                f"{run} numba cache{' (--fast)' if fast else ''}: process {wall:.2f} s = import {parts['import']:.2f} s "
                f"+ model and files {parts['load']:.2f} s + first frame {parts['first_frame']:.2f} s "
                f"(+ {wall - sum(parts.values()):.2f} s interpreter start and exit)",
                flush=True,
            )


def print_differences(folder: Path, names: list[str], reference: str) -> None:
    """How far each revision's first-round disparity PNGs lie from ``reference``'s (in px; the PNGs
    hold disparity * 256, so 1/256 px is their resolution)."""

    def pngs(name: str) -> list[Path]:
        return sorted((folder / f"{name}_0".replace(" ", "_") / "disparity").glob("*.png"))

    expected = [read_disparity_png(path) for path in pngs(reference)]
    for name in names:
        if name == reference:
            continue
        got = [read_disparity_png(path) for path in pngs(name)]
        differences = np.concatenate([np.abs(a - b).ravel() for a, b in zip(got, expected)])
        print(
            f"{name} against {reference}: {len(got)} frames, disparity differs by {differences.mean():.4f} px "
            f"on average, {differences.max():.4f} px at most, {100 * (differences > 0.01).mean():.3f} % of "
            "pixels by more than 0.01 px"
        )


def compare(
    revision: str, checkpoint: str, timestamps: list[int], threads: int, rounds: int, fast: bool
) -> None:
    """Seconds per frame of this checkout's predict against ``revision``'s (see the module doc)."""
    checkpoint = str(
        shipped_path(checkpoint) if checkpoint in shipped_names() else Path(checkpoint).resolve()
    )
    here = Path(__file__).resolve().parents[1] / "src"
    with tempfile.TemporaryDirectory() as tmp:
        commit = export_revision(revision, Path(tmp))
        sources = {commit: (Path(tmp) / "src", "0"), "this checkout": (here, "0")}
        if fast:
            sources["this checkout, --fast"] = (here, "1")
        arguments = [
            checkpoint,
            str(threads),
            json.dumps(timestamps),
            str(RECORDING),
            json.dumps([str(m) for m in MAPS]),
        ]
        arguments.append(str(CALIBRATION))
        times: dict[str, list[float]] = defaultdict(list)
        for round_index in range(rounds):
            order = list(sources.items())
            for name, (src, fast_flag) in order if round_index % 2 == 0 else reversed(order):
                env = {**os.environ, "PYTHONPATH": str(src), "EVSTEREO_NUM_THREADS": str(threads)}
                out = Path(tmp) / "predictions" / f"{name}_{round_index}".replace(" ", "_")
                result = subprocess.run(
                    [sys.executable, "-c", END_TO_END_WORKER, *arguments, fast_flag, str(out)],
                    env=env,
                    capture_output=True,
                    text=True,
                    check=True,
                )
                times[name].append(float(result.stdout.split()[-1]))
            print(
                f"round {round_index + 1}: "
                + ", ".join(f"{name} {values[-1]:.3f} s" for name, values in times.items())
                + f" per frame [load {os.getloadavg()[0]:.1f}]",
                flush=True,
            )
        print_differences(Path(tmp) / "predictions", list(sources), commit)
    old = times[commit]
    for name, new in times.items():
        if name == commit:
            continue
        ratios = [b / a for a, b in zip(old, new)]
        print(
            f"predict end to end, s per frame (median of {rounds}): {commit} {statistics.median(old):.3f}, "
            f"{name} {statistics.median(new):.3f} ({1 / statistics.median(new):.1f} frames/s); "
            f"{name} / {commit} = x{statistics.median(ratios):.2f}"
        )


def profile(checkpoint: str, fast: bool) -> None:
    """The network's profile at 480x640 (and at the fast mode's internal size), as ``predict`` runs it."""
    model = Predictor(PredictorOptions(checkpoint)).model.network  # BatchNorm folded, float32
    sizes = [(480, 640)] + [internal_size(480, 640)] * fast
    for height, width in sizes:
        batch = random_batch(1, height, width, model.config.num_channels)
        batch = {key: batch[key] for key in ("left_mes", "right_mes", "left_motion", "right_motion")}
        print(f"\nthe network at {height}x{width} ({checkpoint}, no gradients):")
        print("\n".join(profile_table(model, batch)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="small-synthetic", help="a shipped model's name or a checkpoint")
    parser.add_argument("--frames", type=int, default=8)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--precision", nargs="+", default=["fp32", "bf16"], choices=PRECISIONS)
    parser.add_argument("--compile", action="store_true", help="also run float32 through torch.compile")
    parser.add_argument("--allocator", choices=("keep", "default"), default="keep")
    parser.add_argument("--compare", metavar="REV", help="end to end against this git revision (see above)")
    parser.add_argument("--rounds", type=int, default=3, help="with --compare: rounds per revision")
    parser.add_argument("--fast", action="store_true", help="also the fast mode (predict --fast)")
    parser.add_argument("--profile", action="store_true", help="where the network's time goes (see above)")
    parser.add_argument("--startup", action="store_true", help="the time before the first frame (see above)")
    args = parser.parse_args()
    if not RECORDING.is_file():
        raise SystemExit(
            f"{RECORDING} is missing: this benchmark reads the real recording of the fixtures (set EVSTEREO_SHARED_DATA)"
        )
    torch.set_num_threads(args.threads)
    kept = keep_freed_memory() if args.allocator == "keep" else False
    print(machine_description())
    print(
        f"{args.threads} threads, {args.model}, {args.frames} frames at 480x640, "
        f"freed memory kept by the allocator: {kept}"
    )
    if args.profile:
        profile(args.model, args.fast)
        return
    if args.startup:
        startup(args.model, args.threads, args.fast)
        return
    source = StereoEventSource.from_files(RECORDING, RECORDING, MAPS)
    timestamps = frame_times(source, args.frames)
    source.close()
    if args.compare:
        compare(args.compare, args.model, timestamps, args.threads, args.rounds, args.fast)
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        reference = None
        variants = [
            (precision, False, fast)
            for precision in args.precision
            for fast in (False, True)[: 1 + args.fast]
        ]
        variants += [("fp32", True, False)] * args.compile
        for precision, compiled, fast in variants:
            name = precision + (" + torch.compile" if compiled else "") + (" --fast" if fast else "")
            start = time.perf_counter()
            stages, disparities = stage_times(
                args.model, timestamps, precision, compiled, folder / f"stages_{name}", fast
            )
            print(f"\n{name}: stage medians over {args.frames} frames [load {os.getloadavg()[0]:.1f}]")
            if compiled:  # predict_recording would compile the model again for every call
                print(
                    f"  (compilation and the {args.frames + 1} frames: {time.perf_counter() - start:.0f} s)"
                )
            total = 0.0
            for stage, values in stages.items():
                median = statistics.median(values)
                total += median
                print(f"  {stage:<28} {1000 * median:8.1f} ms")
            print(f"  {'sum of the stages':<28} {1000 * total:8.1f} ms")
            if not compiled:
                per_frame, start_up = end_to_end(
                    args.model, timestamps, precision, folder / f"predict_{name}", fast
                )
                print(f"  predict_recording: {per_frame:.3f} s per frame, start-up {start_up:.2f} s")
            if reference is None:
                reference, reference_name = disparities, name
            else:
                differences = np.concatenate([np.abs(a - b).ravel() for a, b in zip(disparities, reference)])
                print(
                    f"  against {reference_name}: disparity differs by {differences.mean():.3f} px on average, "
                    f"{differences.max():.2f} px at most"
                )


if __name__ == "__main__":
    main()
