"""``evstereo predict CHECKPOINT LEFT RIGHT --out DIR``: disparity and depth maps for your own recordings."""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from evstereo.commands import CommandError
from evstereo.inference.allocator import keep_freed_memory
from evstereo.inference.follow import follow_recording
from evstereo.inference.onnx_runtime import MissingOnnxError
from evstereo.inference.predict import predict_recording
from evstereo.inference.predictor import PRECISIONS
from evstereo.limits import check_thread_count
from evstereo.models.disparity import ESTIMATORS

HELP = "predict disparity (PNG, colour) and depth (.npy) from a left/right pair of event files"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint",
        help="checkpoint written by evstereo train (or the demo), or a shipped model's name (small-synthetic)",
    )
    parser.add_argument("left", help="left events: DSEC events.h5, Prophesee EVT 2.0 .raw, or .npz")
    parser.add_argument("right", help="right events, same kind as LEFT")
    parser.add_argument(
        "--out", required=True, help="output folder (must be empty or absent, unless --force)"
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a non-empty --out, replacing what an earlier evstereo predict wrote there",
    )
    when = parser.add_mutually_exclusive_group()
    when.add_argument("--timestamps", type=int, nargs="+", metavar="US", help="predict at these times (µs)")
    when.add_argument("--timestamps-file", type=Path, help="a text file with one timestamp (µs) per line")
    when.add_argument(
        "--rate", type=float, default=10.0, help="frames per second over the recording (default 10)"
    )
    parser.add_argument(
        "--rectify-maps", nargs=2, metavar=("LEFT_MAP", "RIGHT_MAP"), help="DSEC rectify_map.h5 files"
    )
    parser.add_argument(
        "--calibration", help="DSEC cam_to_cam.yaml: depth in metres (and rectification maps)"
    )
    parser.add_argument(
        "--window", choices=("count", "time"), help="event window (default: the checkpoint's)"
    )
    parser.add_argument("--num-events", type=int, help="events per window for --window count")
    parser.add_argument("--window-us", type=int, help="window length for --window time")
    parser.add_argument(
        "--sensor-size", type=int, nargs=2, metavar=("HEIGHT", "WIDTH"), help="when files lack it"
    )
    parser.add_argument("--max-frames", type=int, help="predict at most this many frames")
    parser.add_argument(
        "--follow",
        action="store_true",
        help="read LEFT and RIGHT (.raw) as the cameras write them, writing each frame as it comes (with --rate)",
    )
    parser.add_argument(
        "--follow-idle",
        type=float,
        default=5.0,
        metavar="S",
        help="with --follow: stop once neither file has grown for S seconds (default 5)",
    )
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N")
    parser.add_argument(
        "--onnx",
        metavar="MODEL.onnx",
        help="run the network in onnxruntime from this file, exported from CHECKPOINT by evstereo export",
    )
    parser.add_argument(
        "--inference",
        choices=ESTIMATORS,
        help="override how disparity is read from the costs (docs/model.md)",
    )
    parser.add_argument(
        "--precision",
        choices=PRECISIONS,
        default="fp32",
        help="bf16: bfloat16 autocast, faster only on CPUs with native bfloat16 (docs/performance.md)",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="run the network through torch.compile (needs a C++ compiler on CPU; the first frame takes minutes)",
    )
    parser.add_argument("--threads", type=int, help="CPU threads of the network (default: all cores)")


def _whole_number(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        value = float(text)  # "1.7e9" is fine, "1.5" or "inf" is not
        if not value.is_integer():
            raise ValueError(f"{text!r} is not a whole number of microseconds") from None
        return int(value)


def read_timestamps_file(path: Path) -> list[int]:
    """The integer microseconds of a text file with one timestamp per line (at least one)."""
    try:
        timestamps = [_whole_number(v) for v in path.read_text().split()]
    except ValueError as exc:
        raise ValueError(f"{path}: expected one integer timestamp (µs) per line ({exc})") from exc
    if not timestamps:
        raise ValueError(f"{path}: lists no timestamps")
    return timestamps


def run(args: argparse.Namespace) -> int:
    if args.threads is not None:
        torch.set_num_threads(check_thread_count(args.threads, "--threads"))
    keep_freed_memory()
    timestamps = args.timestamps
    if args.timestamps_file is not None:
        timestamps = read_timestamps_file(args.timestamps_file)
    representation = {
        key: value
        for key, value in (
            ("window", args.window),
            ("num_events", args.num_events),
            ("window_us", args.window_us),
        )
        if value is not None
    }
    sensor_size = tuple(args.sensor_size) if args.sensor_size else None
    recording = (args.checkpoint, args.left, args.right, args.out)
    options = dict(
        rate_hz=args.rate,
        rectify_maps=args.rectify_maps,
        calibration_path=args.calibration,
        representation=representation,
        device=args.device,
        inference=args.inference,
        sensor_size=sensor_size,
        max_frames=args.max_frames,
        precision=args.precision,
        compiled=args.compile,
    )
    if args.follow:
        if timestamps is not None or args.force:
            raise ValueError("--follow predicts at --rate into an empty --out: no --timestamps or --force")
        if args.onnx is not None:
            raise ValueError("--follow runs the PyTorch model: no --onnx")
        summary = follow_recording(*recording, **options, idle_s=args.follow_idle)
    else:
        try:
            summary = predict_recording(
                *recording, **options, timestamps=timestamps, force=args.force, onnx_model=args.onnx
            )
        except MissingOnnxError as exc:
            raise CommandError(str(exc)) from exc
    depth = ", depth in metres" if summary.depth else ""
    print(f"{summary.frames} frames (rectification: {summary.rectification}{depth}) -> {summary.out_dir}")
    return 0
