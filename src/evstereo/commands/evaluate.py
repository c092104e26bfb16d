"""``evstereo evaluate CHECKPOINT --data ROOT [--dataset NAME] --split NAME [--out DIR] [--figures N] [--set KEY=VALUE]``.

``--set`` changes the checkpoint's data config for this evaluation, for example
``--set data.representation.num_events=1000000`` for a sensor of another resolution than the one
trained on (``predict --num-events`` does the same for recordings).
"""

from __future__ import annotations

import argparse

from evstereo.apps.evaluate import (
    EVALUATION_VIDEO_FPS,
    EvaluationInputs,
    EvaluationPictures,
    evaluate_checkpoint,
)
from evstereo.commands import add_dataset_option, add_override_option, add_run_options, run_options
from evstereo.models.disparity import ESTIMATORS
from evstereo.video import DEFAULT_CODEC, VIDEO_CODECS

HELP = "evaluate a checkpoint on a split: tables like the paper's 1, 3 and 4, JSON, Fig. 4-style panels"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint",
        help="checkpoint written by evstereo train (best.pt, last.pt), or a shipped model's name (small-synthetic)",
    )
    parser.add_argument(
        "--data", required=True, help="the data set's root: DSEC, MVSEC or M3ED as downloaded, or synthetic"
    )
    add_dataset_option(parser)
    parser.add_argument("--split", default="ablation_val", help="split name (default: ablation_val)")
    parser.add_argument(
        "--out",
        help="write metrics.json, report.md, report.html and figures/ here (an empty or new folder, unless --force)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a non-empty --out, replacing what evaluate wrote there",
    )
    parser.add_argument(
        "--figures", type=int, default=0, help="write Fig. 4-style panels of the first N frames"
    )
    parser.add_argument(
        "--video",
        metavar="OUT.mp4",
        help="also write a video of every frame: events, prediction, ground truth and error side by side "
        "(outside --out; --force replaces it)",
    )
    parser.add_argument(
        "--video-codec",
        choices=tuple(VIDEO_CODECS),
        default=DEFAULT_CODEC,
        help=f"{', '.join(f'{k}: {v}' for k, v in VIDEO_CODECS.items())} (default {DEFAULT_CODEC})",
    )
    parser.add_argument(
        "--video-fps", type=float, default=EVALUATION_VIDEO_FPS, help="the video's frame rate (default 10)"
    )
    add_run_options(parser)
    parser.add_argument(
        "--inference",
        choices=ESTIMATORS,
        help="override how disparity is read from the costs (docs/model.md)",
    )
    parser.add_argument(
        "--cache-dir", help="representation cache to read (default: the one of the training config)"
    )
    parser.add_argument(
        "--hints",
        metavar="none|proxy|gt:DENSITY[:NOISE]|DIR",
        help="hints for a hint-trained model: proxy (self-guided, no ground truth), gt:0.05:0.5 (a simulated "
        "LiDAR on 5 %% of the pixels with 0.5 px noise, drawn from the ground truth) or a folder of "
        "per-frame disparity PNGs, DIR/SEQUENCE/NNNNNN.png (docs/guided.md)",
    )
    add_override_option(
        parser,
        "change the checkpoint's data config, e.g. --set data.representation.num_events=1000000 (repeatable)",
    )


def run(args: argparse.Namespace) -> int:
    content = evaluate_checkpoint(
        args.checkpoint,
        args.data,
        args.split,
        args.out,
        EvaluationPictures(args.figures, args.video, args.video_codec, args.video_fps),
        run_options(args),
        args.inference,
        EvaluationInputs(
            (*args.overrides, *([f"dataset={args.dataset}"] if args.dataset else [])),
            args.cache_dir,
            args.hints,
        ),
        force=args.force,
    )
    print(content["markdown"])
    if args.out:
        print(f"written: {args.out}/metrics.json, {args.out}/report.md, {args.out}/report.html")
    if args.video:
        print(f"video: {args.video}")
    return 0
