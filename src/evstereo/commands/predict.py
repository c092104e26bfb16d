"""``evstereo predict CHECKPOINT LEFT RIGHT --out DIR``: disparity and depth maps for your own recordings;
``evstereo predict CHECKPOINT DATA_FILE --out DIR`` for an MVSEC ``*_data.hdf5`` or M3ED ``*_data.h5``,
which holds both cameras (rectified and given depth by its data set's calibration)."""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
import yaml

from evstereo.commands import CommandError, add_override_option
from evstereo.config import ConfigError, parse_yaml, quoted, yaml_problem
from evstereo.inference.allocator import keep_freed_memory
from evstereo.inference.follow import FollowOptions, follow_recording
from evstereo.inference.onnx_runtime import MissingOnnxError
from evstereo.inference.predict import PredictOptions, predict_recording
from evstereo.inference.predictor import DEFAULT_RATE_HZ, PRECISIONS, PredictorOptions
from evstereo.inference.views import POINT_COLOURS, ViewOptions
from evstereo.io_utils import check_input_file
from evstereo.limits import MAX_TIMESTAMPS_FILE_BYTES, check_thread_count
from evstereo.models.disparity import ESTIMATORS
from evstereo.video import DEFAULT_CODEC, VIDEO_CODECS

HELP = "predict disparity (PNG, colour) and depth (.npy) from a left/right pair of event files"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint",
        help="checkpoint written by evstereo train (or the demo), or a shipped model's name (small-synthetic)",
    )
    parser.add_argument(
        "left",
        help="left events: DSEC events.h5, Prophesee EVT 2.0 .raw, or .npz; or an MVSEC *_data.hdf5 / "
        "M3ED *_data.h5 holding both cameras (then no RIGHT)",
    )
    parser.add_argument("right", nargs="?", help="right events, same kind as LEFT")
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
        "--rate",
        type=float,
        default=DEFAULT_RATE_HZ,
        help=f"frames per second over the recording (default {DEFAULT_RATE_HZ:g})",
    )
    parser.add_argument(
        "--rectify-maps", nargs=2, metavar=("LEFT_MAP", "RIGHT_MAP"), help="DSEC rectify_map.h5 files"
    )
    parser.add_argument(
        "--calibration",
        help="DSEC cam_to_cam.yaml: depth in metres (and rectification maps); for an MVSEC file the "
        "scene's <scene>_calib.zip (default: the one beside it)",
    )
    add_override_option(
        parser,
        "change the checkpoint's event representation, e.g. --set data.representation.window=time "
        "--set data.representation.window_us=50000 (repeatable; keys under data.representation)",
    )
    parser.add_argument(
        "--window", choices=("count", "time"), help="shorthand for --set data.representation.window=..."
    )
    parser.add_argument("--num-events", type=int, help="shorthand for --set data.representation.num_events=N")
    parser.add_argument("--window-us", type=int, help="shorthand for --set data.representation.window_us=US")
    parser.add_argument(
        "--sensor-size", type=int, nargs=2, metavar=("HEIGHT", "WIDTH"), help="when files lack it"
    )
    parser.add_argument("--max-frames", type=int, help="predict at most this many frames")
    parser.add_argument(
        "--quiet", action="store_true", help="no frame count and no progress bar (on standard error)"
    )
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
    add_view_arguments(parser)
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
    parser.add_argument(
        "--fast",
        action="store_true",
        help="the fast mode: the network at half the frame's height and width, about 2.6x faster, "
        "at a measured cost in accuracy (docs/performance.md)",
    )
    add_hint_options(parser)


def add_hint_options(parser: argparse.ArgumentParser) -> None:
    """``--hints`` and ``--lidar``, for a model trained with hints (docs/guided.md)."""
    parser.add_argument(
        "--hints",
        metavar="proxy|DIR",
        help="hints for a hint-trained model: 'proxy' (the proxy labels of each frame's own events, "
        "self-guided) or a folder of per-frame disparity PNGs (DSEC format) or depth .npy (metres, "
        "with --calibration), named by timestamp (us) or frame index (six digits)",
    )
    parser.add_argument(
        "--lidar",
        metavar="FILE|DIR",
        help="LiDAR points (.npy, N x 3 metres in the LiDAR frame; one file or one per frame) projected "
        "with --calibration and the cam_to_lidar.yaml beside it",
    )


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """``--video``, ``--pointcloud`` and their settings (:mod:`evstereo.inference.views`)."""
    views = parser.add_argument_group('video and point clouds (docs/engine.md, "Seeing the depth")')
    views.add_argument(
        "--video",
        metavar="OUT.mp4",
        help="also write a video: the left events, the disparity and (with --calibration) the depth of each "
        "frame side by side, its timestamp written on it (outside --out; --force replaces it)",
    )
    views.add_argument(
        "--video-codec",
        choices=tuple(VIDEO_CODECS),
        default=DEFAULT_CODEC,
        help=f"{', '.join(f'{k}: {v}' for k, v in VIDEO_CODECS.items())} (default {DEFAULT_CODEC}; "
        "avc1 only where OpenCV has an H.264 encoder)",
    )
    views.add_argument("--video-fps", type=float, help="the video's frame rate (default: --rate, real time)")
    views.add_argument(
        "--pointcloud",
        action="store_true",
        help="write OUT/pointcloud/NNNNNN.ply, 3D points in metres in the rectified left camera (needs --calibration)",
    )
    views.add_argument(
        "--pointcloud-every",
        type=int,
        default=1,
        metavar="N",
        help="with --pointcloud: every N-th frame only",
    )
    views.add_argument(
        "--pointcloud-colour",
        choices=POINT_COLOURS,
        default="disparity",
        help="colour the points by the disparity's colour picture or by the event picture",
    )
    views.add_argument(
        "--depth-range",
        type=float,
        nargs=2,
        metavar=("NEAR", "FAR"),
        help="metres: the video's depth scale and the points kept (default: the depth of the largest "
        "disparity to that of 4 px)",
    )


def view_options(args: argparse.Namespace) -> ViewOptions:
    """The video and point clouds the arguments ask for."""
    return ViewOptions(
        video=args.video,
        video_codec=args.video_codec,
        video_fps=args.video_fps,
        replace_video=args.force,
        pointcloud_every=args.pointcloud_every if args.pointcloud else None,
        pointcloud_colour=args.pointcloud_colour,
        depth_range=None if args.depth_range is None else tuple(args.depth_range),
    )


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
    check_input_file(path, "timestamps file", CommandError, MAX_TIMESTAMPS_FILE_BYTES)
    try:
        timestamps = [_whole_number(v) for v in path.read_text().split()]
    except ValueError as exc:
        raise CommandError(f"{path}: expected one integer timestamp (µs) per line ({exc})") from exc
    if not timestamps:
        raise CommandError(f"{path}: lists no timestamps")
    return timestamps


#: The config section ``predict --set`` may change: the checkpoint's event representation.
REPRESENTATION_KEYS = "data.representation."
#: The fields of ``--set data.representation.*`` that have a shorthand flag (``--num-events`` ...).
REPRESENTATION_SHORTHANDS = ("window", "num_events", "window_us")


def representation_changes(args: argparse.Namespace) -> dict:
    """The changes to the checkpoint's representation that ``--set data.representation.KEY=VALUE``
    (values read as YAML) and its shorthands (``--window``, ``--num-events``, ``--window-us``) ask for.

    Raises:
        ConfigError: an item that is not ``KEY=VALUE``, a key outside ``data.representation``, a
            value that is not YAML, or a key given twice with different values.
    """
    changes: dict = {}

    def change(key: str, value, given: str) -> None:
        if key in changes and changes[key] != value:
            raise ConfigError(
                f"{given}: {REPRESENTATION_KEYS}{key} is given twice, as {changes[key]!r} and {value!r}"
            )
        changes[key] = value

    for key in REPRESENTATION_SHORTHANDS:
        value = getattr(args, key)
        if value is not None:
            change(key, value, f"--{key.replace('_', '-')} {value}")
    for item in args.overrides:
        key, equals, raw = item.partition("=")
        key = key.strip()
        if not equals:
            raise ConfigError(f"--set {quoted(item)} must look like key=value")
        if not key.startswith(REPRESENTATION_KEYS) or key == REPRESENTATION_KEYS:
            raise ConfigError(
                f"--set {quoted(item)}: predict changes only the checkpoint's event representation, "
                f"keys {REPRESENTATION_KEYS}* (e.g. {REPRESENTATION_KEYS}num_events=100000)"
            )
        try:
            value = parse_yaml(raw) if raw.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {quoted(item)}: the value is not YAML ({yaml_problem(exc)})") from None
        except RecursionError:
            raise ConfigError(f"--set {quoted(item)}: the value is nested too deeply") from None
        change(key[len(REPRESENTATION_KEYS) :], value, f"--set {item}")
    return changes


def predictor_options(args: argparse.Namespace) -> PredictorOptions:
    """The options of the Predictor the arguments ask for."""
    return PredictorOptions(
        checkpoint=args.checkpoint,
        representation=representation_changes(args),
        rectify_maps=args.rectify_maps,
        calibration=args.calibration,
        sensor_size=args.sensor_size,
        device=args.device,
        precision=args.precision,
        compiled=args.compile,
        inference=args.inference,
        onnx_model=args.onnx,
        hints=args.hints,
        lidar=args.lidar,
        fast=args.fast,
    )


def run(args: argparse.Namespace) -> int:
    if args.threads is not None:
        torch.set_num_threads(check_thread_count(args.threads, "--threads"))
    keep_freed_memory()
    timestamps = args.timestamps
    if args.timestamps_file is not None:
        timestamps = read_timestamps_file(args.timestamps_file)
    recording = (args.left, args.right, args.out)
    try:
        if args.follow:
            if args.right is None:
                raise CommandError("--follow reads two growing .raw files: give LEFT and RIGHT")
            if timestamps is not None or args.force:
                raise CommandError(
                    "--follow predicts at --rate into an empty --out: no --timestamps or --force"
                )
            options = FollowOptions(
                predictor_options(args),
                *recording,
                args.rate,
                args.max_frames,
                idle_s=args.follow_idle,
                views=view_options(args),
            )
            summary = follow_recording(options)
        else:
            options = PredictOptions(
                predictor_options(args),
                *recording,
                timestamps,
                args.rate,
                args.max_frames,
                args.force,
                progress=not args.quiet,
                views=view_options(args),
            )
            summary = predict_recording(options)
    except MissingOnnxError as exc:
        raise CommandError(str(exc)) from exc
    depth = ", depth in metres" if summary.depth else ""
    print(f"{summary.frames} frames (rectification: {summary.rectification}{depth}) -> {summary.out_dir}")
    if args.video:
        print(f"video: {args.video}")
    return 0
