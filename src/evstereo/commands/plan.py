"""``evstereo plan CONFIG [--gpus N] [--gpu-memory GB] [--set ...]``: GPU memory of a training step.

Measures on the CPU (a few seconds) what one training step of the config's model keeps for backward
at two small sizes, scales it to ``data.crop`` and the pairs per GPU, and prints per-GPU memory in
float32 and under bfloat16 autocast, whether it fits, and what would (:mod:`evstereo.training.memory_plan`).
"""

from __future__ import annotations

import argparse

from evstereo.commands import add_override_option
from evstereo.experiment.config import load_experiment, resolve
from evstereo.training.memory_plan import format_plan, plan_memory

HELP = "plan the GPU memory of a training config: per-GPU GiB in fp32 and bf16, and what would make it fit"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", help="experiment config YAML (see configs/)")
    parser.add_argument(
        "--gpus", type=int, default=1, metavar="N", help="GPUs sharing train.batch_size (default 1)"
    )
    parser.add_argument(
        "--gpu-memory",
        type=float,
        default=24.0,
        metavar="GB",
        help="memory of one GPU as sold (24 for an RTX 3090; NVIDIA's GB are GiB), default 24",
    )
    add_override_option(parser, "override a config value, e.g. --set train.batch_size=8")


def run(args: argparse.Namespace) -> int:
    config = resolve(load_experiment(args.config, args.overrides))
    print(format_plan(plan_memory(config, args.gpus, args.gpu_memory), args.config))
    return 0
