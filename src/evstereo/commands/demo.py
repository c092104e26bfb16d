"""``evstereo demo [--minutes N] [--out DIR]``: the main job end to end on built-in synthetic data."""

from __future__ import annotations

import argparse
import math

from evstereo.apps.demo import DEFAULT_MINUTES, EXPERIMENT_FILES, run_demo
from evstereo.commands import CommandError, add_override_option

HELP = "generate synthetic stereo events, train EV-MGDispNet for a few minutes, compare with SGBM, report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--minutes",
        type=float,
        help=(
            f"training budget in minutes (default {DEFAULT_MINUTES['demo']['cpu']:g} on CPU, "
            f"{DEFAULT_MINUTES['demo']['cuda']:g} on a GPU; {DEFAULT_MINUTES['tiny']['cpu']:g} for --preset tiny)"
        ),
    )
    parser.add_argument("--out", default="evstereo_demo", help="output folder (default: evstereo_demo)")
    parser.add_argument("--data", help="the demo data set (generated there if absent; default: OUT/data)")
    parser.add_argument("--device", default="auto", help="auto, cpu or cuda (default: auto)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--preset",
        choices=sorted(EXPERIMENT_FILES),
        default="demo",
        help="synthetic preset (tiny: a smoke run)",
    )
    add_override_option(
        parser,
        "override the preset's config (configs/demo.yaml), e.g. --set optim.lr=3e-3 "
        "(seed, data root, device and budget come from the options above)",
    )


def run(args: argparse.Namespace) -> int:
    if args.minutes is not None and not (math.isfinite(args.minutes) and args.minutes > 0):
        raise CommandError(f"--minutes must be a positive number of minutes, got {args.minutes:g}")
    content = run_demo(args.out, args.minutes, args.device, args.data, args.seed, args.overrides, args.preset)
    tables = [(f"test frames ({content['test_split']})", content["methods"])]
    if "held_out" in content:
        tables.append(
            (f"held-out family ({content['held_out']['test_split']})", content["held_out"]["methods"])
        )
    if "held_out_adapted" in content:
        adapted = content["held_out_adapted"]
        tables.append((f"held-out family after adaptation to {adapted['adapt_split']}", adapted["methods"]))
    for title, methods in tables:
        print(f"{title}:\n{'method':<36} {'MAE':>7} {'RMSE':>7} {'1PE':>7} {'2PE':>7} {'density':>8}")
        for name, result in methods.items():
            e = result["pooled"]
            print(
                f"{name:<36} {e['mae']:7.3f} {e['rmse']:7.3f} {e['1pe']:7.2f} {e['2pe']:7.2f} {100 * e['density']:7.1f}%"
            )
    target = content["target"]
    print(
        f"target {'met' if target['met'] else 'NOT met'}: model/SGBM {target['ratio_to_sgbm']:.2f}, "
        f"model/SGBM filled {target['ratio_to_sgbm_filled']:.2f}, model/median {target['ratio_to_median']:.2f}"
    )
    print(f"report: {args.out}/report.md, {args.out}/report.html (opens in a browser)")
    return 0
