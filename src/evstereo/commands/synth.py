"""``evstereo synth --preset NAME --out DIR [--layout dsec|mvsec]``: generate a synthetic stereo
event data set (DSEC layout, or written again in MVSEC's: :mod:`evstereo.synthetic.layouts`)."""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

from evstereo.commands import CommandError, add_override_option
from evstereo.config import apply_overrides
from evstereo.synthetic import PRESET_NAMES, SENSOR_PRESETS, generate, get_preset, read_meta, sensor_preset
from evstereo.synthetic.layouts import LAYOUTS, convert_tree

HELP = "generate a synthetic stereo event data set with exact disparity, in the DSEC layout"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", required=True, metavar="NAME", help=f"one of: {', '.join(PRESET_NAMES)}")
    parser.add_argument(
        "--out", required=True, metavar="DIR", help="folder to create (must be empty or absent)"
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0); same seed, same data")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: one per CPU)")
    parser.add_argument(
        "--preview",
        action="store_true",
        help="also write preview/<seq>.png per sequence and preview/families.png",
    )
    parser.add_argument(
        "--sensor",
        choices=sorted(SENSOR_PRESETS),
        help="event sensor preset (default: the preset's, realistic); applied before --set",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing synthetic data set in DIR")
    add_override_option(
        parser, "override a preset parameter, e.g. --set dataset.num_train_sequences=4 (repeatable)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--layout",
        choices=LAYOUTS,
        default="dsec",
        help="the benchmark layout to write (default dsec; mvsec: indoor_flying1.. as MVSEC's files; m3ed)",
    )


def run(args: argparse.Namespace) -> int:
    config = get_preset(args.preset)
    if args.sensor:
        config = dataclasses.replace(config, events=sensor_preset(args.sensor))
    config = apply_overrides(config, args.overrides)
    start = time.perf_counter()
    if args.layout != "dsec":
        return _other_layout(args, config, start)
    root = generate(
        config,
        args.out,
        seed=args.seed,
        workers=args.workers,
        preview=args.preview,
        force=args.force,
        progress=not args.quiet,
    )
    elapsed = time.perf_counter() - start
    summary = read_meta(root).summary
    print(
        f"wrote {summary['num_sequences']} sequences, {summary['num_disparity_maps']} disparity maps to {root} "
        f"in {elapsed:.1f} s"
    )
    for name, part in [("all", summary), *summary.get("families", {}).items()]:
        print(
            f"{name:>8}: {part['num_sequences']} sequences, events per camera "
            f"{part['mean_event_rate_per_camera_hz'] / 1e6:.3f} Mev/s ({part['mean_events_per_camera_per_50ms']:.0f} "
            f"per 50 ms), disparity {part['disparity_min_px']:.2f}-{part['disparity_max_px']:.1f} px, "
            f"valid {100 * part['mean_valid_disparity_fraction']:.1f} %"
        )
    return 0


def _other_layout(args: argparse.Namespace, config, start: float) -> int:
    out = Path(args.out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise CommandError(f"--out {out}: must be an empty folder or absent for --layout {args.layout}")
    with tempfile.TemporaryDirectory(prefix="evstereo-synth-") as staging:
        dsec_root = generate(
            config, Path(staging) / "dsec", seed=args.seed, workers=args.workers, progress=not args.quiet
        )
        convert_tree(dsec_root, out, args.layout)
    print(
        f"wrote the {args.layout} layout of preset {config.name!r} to {out} in {time.perf_counter() - start:.1f} s"
    )
    return 0
