"""``evstereo preprocess CONFIG``: write the cached event representations of a data config.

CONFIG is a YAML file: an experiment config with a ``data:`` section, or a file whose top level is
a data config (``root``, ``cache_dir``, ``representation``, ...). Overrides are relative to the
data config: ``--set cache_dir=/scratch/cache --set representation.tau_us=20000``. Rerunning
writes only what is missing and rewrites damaged files (it reads every cached frame back); an
interrupted run leaves no partial file.
"""

from __future__ import annotations

import argparse

from evstereo.commands import add_dataset_option, add_override_option
from evstereo.data.cache import preprocess
from evstereo.data.config import load_data_config
from evstereo.data.datasets import resolve_benchmark

HELP = "cache the event representations (MES, motion maps) of a data config's splits"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", metavar="CONFIG", help="YAML with a data: section, or a data config itself")
    add_override_option(parser, "override a data config value, e.g. --set cache_dir=/tmp/cache (repeatable)")
    parser.add_argument(
        "--splits",
        nargs="+",
        metavar="SPLIT",
        help="splits to cache, each a split name of the root's data set (DSEC: ablation_train, test:-indoor, "
        "...; MVSEC: split1_test, ...; M3ED: train:car, ...; docs/datasets.md); default: the config's "
        "train_split, val_split and test_split",
    )
    add_dataset_option(parser)
    parser.add_argument(
        "--workers", type=int, metavar="N", help="processes (default: the config's num_workers; 0: this one)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    overrides = list(args.overrides) + ([f"dataset={args.dataset}"] if args.dataset else [])
    config = load_data_config(args.config, overrides)
    benchmark = resolve_benchmark(config)
    for split in args.splits or ():
        benchmark.check_split(split)  # every name is checked before any sequence is opened
    report = preprocess(config, args.splits, args.workers, progress=not args.no_progress)
    print("\n".join(report.lines()))
    return 0
