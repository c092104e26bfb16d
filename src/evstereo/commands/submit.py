"""``evstereo submit CHECKPOINT --dsec-root ROOT --out FILE.zip``."""

from __future__ import annotations

import argparse

from evstereo.apps.submit import make_submission
from evstereo.commands import add_run_options, run_options
from evstereo.models.disparity import ESTIMATORS

HELP = "predict the DSEC test sequences and write a validated benchmark submission zip"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="checkpoint written by evstereo train, or a shipped model's name")
    parser.add_argument("--dsec-root", required=True, help="DSEC root holding test/ (and its csv timestamps)")
    parser.add_argument("--out", required=True, help="the .zip to write")
    parser.add_argument("--force", action="store_true", help="replace an existing --out zip")
    add_run_options(parser)
    parser.add_argument(
        "--inference",
        choices=ESTIMATORS,
        help="override how disparity is read from the costs (docs/model.md)",
    )


def run(args: argparse.Namespace) -> int:
    submission = make_submission(
        args.checkpoint, args.dsec_root, args.out, run_options(args), args.inference, args.force
    )
    total = sum(submission.sequences.values())
    kind = (
        "DSEC benchmark submission" if submission.official else "submission-format zip (not DSEC's test set)"
    )
    print(f"{kind}: {total} disparity maps of {len(submission.sequences)} sequences -> {submission.path}")
    return 0
