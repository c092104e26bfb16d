"""Subcommands of the ``evstereo`` command, one module each (see :mod:`evstereo.cli`)."""

from __future__ import annotations

import argparse

from evstereo.data.datasets import DATASET_CHOICES
from evstereo.errors import EvstereoError
from evstereo.experiment.device import INFERENCE_PRECISIONS, RunOptions


class CommandError(EvstereoError):
    """An error to report to the user in one line, without a traceback (exit code 2)."""


def add_override_option(parser: argparse.ArgumentParser, description: str) -> None:
    """``--set KEY=VALUE`` (repeatable), collected into ``args.overrides``."""
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=description
    )


def add_dataset_option(parser: argparse.ArgumentParser) -> None:
    """``--dataset auto|dsec|mvsec|m3ed``: the benchmark whose layout the data root has (``args.dataset``,
    None when not given)."""
    parser.add_argument(
        "--dataset",
        choices=DATASET_CHOICES,
        help="the layout of the data root (default: auto, detected from its files; docs/datasets.md)",
    )


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """``--device``, ``--precision``, ``--workers``, ``--batch-size`` of a command that runs a model
    over a data set (read back with :func:`run_options`)."""
    parser.add_argument(
        "--device", default="auto", help="auto (CUDA where available), cpu, cuda or cuda:N (default: auto)"
    )
    parser.add_argument(
        "--precision",
        choices=tuple(INFERENCE_PRECISIONS),
        default="fp32",
        help="autocast: bf16 (GPUs from Ampere on, CPUs with native bfloat16), fp16 (CUDA only); default fp32",
    )
    parser.add_argument(
        "--workers",
        type=int,
        help="DataLoader workers (default: 4 on a GPU, fewer on small machines; 0 on the CPU)",
    )
    parser.add_argument("--batch-size", type=int, default=1, help="frames per forward pass (default 1)")


def run_options(args: argparse.Namespace) -> RunOptions:
    return RunOptions(args.device, args.precision, args.workers, args.batch_size)
