"""``evstereo export CHECKPOINT|NAME --onnx OUT.onnx`` (a verified ONNX graph) or ``--weights OUT.pt``
(the model without its training state, as the package ships its models)."""

from __future__ import annotations

import argparse

from evstereo.commands import CommandError
from evstereo.data.layout import SENSOR_SIZE
from evstereo.experiment.loading import export_weights
from evstereo.inference.onnx_export import TOLERANCE_PX, export_checkpoint
from evstereo.inference.onnx_runtime import MissingOnnxError

HELP = "export a trained model to ONNX (verified against PyTorch with onnxruntime) or to a weights file"

#: Measured with torch 2.13: torch.export accepts height and width as multiples of 24 (24 * Dim), but
#: the level sizes of the deformable attention (Python ints: its split sizes, its gather indices)
#: become constants of the graph, which then fails at any size but the traced one.
DYNAMIC_REFUSAL = (
    "--dynamic is not supported: the deformable attention's level sizes become constants of the graph, "
    "so it runs only at the size it was traced at; export one file per sensor size with --height and --width"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint", help="checkpoint written by evstereo train (or the demo), or a shipped model's name"
    )
    target = parser.add_mutually_exclusive_group(required=True)
    target.add_argument("--onnx", metavar="OUT.onnx", help="the ONNX file to write")
    target.add_argument(
        "--weights",
        metavar="OUT.pt",
        help="write the model's config and weights without the training state (docs/weights.md)",
    )
    parser.add_argument("--height", type=int, help=f"ONNX input height (default {SENSOR_SIZE[0]}, DSEC)")
    parser.add_argument("--width", type=int, help=f"ONNX input width (default {SENSOR_SIZE[1]}, DSEC)")
    parser.add_argument(
        "--fast",
        action="store_true",
        help="the fast mode's graph: the network at half the frame's height and width, for predict --onnx --fast",
    )
    parser.add_argument(
        "--dynamic",
        action="store_true",
        help="dynamic height and width: not supported (see docs/engine.md, 'Export to ONNX')",
    )


def run(args: argparse.Namespace) -> int:
    if args.weights is not None:
        if args.dynamic or args.fast or args.height is not None or args.width is not None:
            raise CommandError(
                "--height, --width, --fast and --dynamic are ONNX options: a weights file fits every input size"
            )
        path = export_weights(args.checkpoint, args.weights)
        print(f"{path}: model weights and config, {path.stat().st_size / 1e6:.2f} MB")
        return 0
    if args.dynamic:
        raise CommandError(DYNAMIC_REFUSAL)
    try:
        height = SENSOR_SIZE[0] if args.height is None else args.height
        width = SENSOR_SIZE[1] if args.width is None else args.width
        result = export_checkpoint(args.checkpoint, args.onnx, height, width, fast=args.fast)
    except MissingOnnxError as exc:
        raise CommandError(str(exc)) from exc
    mode = f" (the fast mode of {height}x{width} frames)" if args.fast else ""
    print(
        f"{result.path}: inputs {result.height}x{result.width}{mode}; onnxruntime matches PyTorch to "
        f"{result.max_difference_px:.2g} px (tolerance {TOLERANCE_PX:g} px); export took {result.export_s:.0f} s"
    )
    return 0
