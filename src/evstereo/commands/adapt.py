"""``evstereo adapt CHECKPOINT|NAME --data ROOT [--dataset NAME] [--split SPLIT] --out RUN [--minutes M] [--set ...]``,
``evstereo adapt CHECKPOINT LEFT RIGHT [--calibration CAM_TO_CAM] --out RUN`` and
``evstereo adapt --resume RUN``: fine-tune a model to your own rig from its events, without ground
truth (:mod:`evstereo.apps.adapt`, ``docs/adapt.md``).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from evstereo.apps.adapt import AdaptError, AdaptJob, AdaptTarget, adapt
from evstereo.commands import CommandError, add_dataset_option, add_override_option

HELP = "adapt a trained model to your own recordings without ground truth (proxy labels, census loss)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", nargs="?", help="checkpoint or shipped model name (small-synthetic)")
    parser.add_argument(
        "recordings", nargs="*", metavar="LEFT RIGHT", help="two event files (.h5, .raw, .npz)"
    )
    parser.add_argument(
        "--data", type=Path, metavar="ROOT", help="a DSEC, MVSEC or M3ED root (no ground truth needed)"
    )
    add_dataset_option(parser)
    parser.add_argument("--split", default="train", help="the split of --data to adapt to (default: train)")
    parser.add_argument("--calibration", type=Path, help="DSEC cam_to_cam.yaml of LEFT RIGHT (rectification)")
    parser.add_argument("--out", type=Path, help="the run folder to write")
    parser.add_argument("--minutes", type=float, default=10.0, help="time budget, all stages (default 10)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto (default cpu)")
    parser.add_argument("--resume", type=Path, metavar="RUN", help="continue the adaptation in RUN")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_override_option(
        parser,
        "adapt.KEY=VALUE (e.g. adapt.lr=5e-5, adapt.self_training_rounds=1) or data.KEY=VALUE "
        "(e.g. data.representation.events_per_pixel=1.1)",
    )


def run(args: argparse.Namespace) -> int:
    if args.resume is not None:
        if args.checkpoint or args.recordings or args.data or args.calibration or args.dataset:
            raise CommandError(
                "--resume RUN continues an adaptation as it was set up: no CHECKPOINT, files, --data or --dataset"
            )
        if args.out is not None and args.out != args.resume:
            raise CommandError("--out and --resume name different run folders")
        job = AdaptJob(
            "", AdaptTarget(), str(args.resume), args.minutes, tuple(args.overrides), args.device, True
        )
    else:
        if not args.checkpoint:
            raise CommandError("give the CHECKPOINT (or shipped model name) to adapt")
        if args.out is None:
            raise CommandError("give the run folder to write: --out RUN")
        if (args.data is None) == (not args.recordings):
            raise CommandError("give either --data ROOT or the two event files LEFT RIGHT")
        if args.recordings and len(args.recordings) != 2:
            raise CommandError(f"give two event files, LEFT and RIGHT; got {len(args.recordings)}")
        if args.dataset is not None and args.data is None:
            raise CommandError("--dataset names the layout of --data ROOT; give --data")
        if args.data is not None:
            target = AdaptTarget(root=str(args.data), split=args.split, dataset=args.dataset or "auto")
        else:
            calibration = str(args.calibration) if args.calibration else ""
            target = AdaptTarget(left=args.recordings[0], right=args.recordings[1], calibration=calibration)
        job = AdaptJob(
            args.checkpoint, target, str(args.out), args.minutes, tuple(args.overrides), args.device
        )
    job = dataclasses.replace(job, progress=not args.no_progress)
    try:
        result = adapt(job)
    except AdaptError as exc:
        raise CommandError(str(exc)) from exc
    before, after = result.before, result.after
    print(
        f"adapted {result.steps} steps on {result.frames} frames in {result.seconds / 60:.1f} min -> "
        f"{result.run_dir / 'checkpoints' / 'last.pt'}\n"
        f"proxy labels: {100 * result.proxy_density:.1f} % of the pixels; agreement with them: "
        f"{before['mae_px']:.3f} px / {before['within_1px_percent']:.1f} % within 1 px before, "
        f"{after['mae_px']:.3f} px / {after['within_1px_percent']:.1f} % after"
    )
    return 0
