"""``evstereo train CONFIG [--set key=value ...] [--out RUN_DIR]`` and ``evstereo train --resume RUN_DIR``.

``--data-root NEW`` replaces ``data.root``; with ``--resume`` it continues a run whose data moved
(nothing else may change). ``--resume RUN_DIR --extend-to STEPS`` trains a finished (or stopped) run
on to a later last step. A run folder is locked while a run trains in it: a second run there is
refused with the PID of the first.

Under ``torchrun --nproc_per_node N -m evstereo train ...`` every process runs this command and the
run is data-parallel (DDP); the batch size in the config is the total over all processes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from evstereo.commands import CommandError, add_dataset_option, add_override_option
from evstereo.experiment.config import ExperimentConfig, load_experiment
from evstereo.limits import MAX_STEPS, check_count
from evstereo.training.distributed import PeerFailed, same_on_every_rank
from evstereo.training.run_dir import tensorboard_installed
from evstereo.training.trainer import TrainingDiverged, train

HELP = "train EV-MGDispNet from an experiment config (YAML); resumable, DDP through torchrun"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?", help="experiment config YAML (see configs/)")
    add_override_option(parser, "override a config value, e.g. --set optim.lr=1e-3 --set model.use_mga=false")
    parser.add_argument("--out", type=Path, help="run directory (default: runs/<config name>)")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue the run in RUN_DIR exactly")
    parser.add_argument(
        "--init",
        metavar="CHECKPOINT|NAME",
        help="a new run starts from these weights (a checkpoint or shipped model of the same shape; "
        "weights only: a fresh optimiser and schedule)",
    )
    parser.add_argument(
        "--data-root",
        type=Path,
        metavar="ROOT",
        help="the data set's root (data.root); with --resume: continue a run whose data moved",
    )
    add_dataset_option(parser)
    parser.add_argument(
        "--extend-to",
        type=int,
        metavar="STEPS",
        help="with --resume: train on to this step (a new train.max_steps; the cosine is stretched to it, docs/engine.md)",
    )


def checked_arguments(args: argparse.Namespace) -> tuple[ExperimentConfig | None, Path]:
    """The config (None for a plain ``--resume``) and the run folder the arguments name; raises
    CommandError / ConfigError for arguments that do not fit together or a config it refuses."""
    if args.config is None and args.resume is None:
        raise CommandError("give a CONFIG for a new run or --resume RUN_DIR")
    if args.extend_to is not None:
        check_count(args.extend_to, "--extend-to", MAX_STEPS)
    if args.init is not None and args.resume is not None:
        raise CommandError("--init starts a new run from weights; --resume continues one: not both")
    if args.dataset is not None and args.config is None:
        raise CommandError("--dataset changes data.dataset of the CONFIG; a resumed run keeps its own")
    overrides = list(args.overrides) + ([f"data.dataset={args.dataset}"] if args.dataset else [])
    overrides += [f"train.init_from={args.init}"] if args.init else []
    config = load_experiment(args.config, overrides) if args.config else None
    if args.resume is not None:
        if args.out is not None and args.out != args.resume:
            raise CommandError("--out and --resume name different run directories")
        if args.overrides and config is None:
            raise CommandError("--set needs the CONFIG it modifies")
        run_dir = args.resume
    else:
        run_dir = args.out or Path("runs") / config.name
    return config, run_dir


def run(args: argparse.Namespace) -> int:
    with same_on_every_rank():
        config, run_dir = checked_arguments(args)
    try:
        result = train(
            config,
            run_dir,
            resume=args.resume is not None,
            data_root=args.data_root,
            extend_to=args.extend_to,
        )
    except (TrainingDiverged, PeerFailed) as exc:
        raise CommandError(str(exc)) from exc
    print(
        f"{result.stopped_because}: {result.steps} steps, {result.epochs_completed} epochs in "
        f"{result.train_seconds:.0f} s; best validation MAE {result.best_val_mae:.3f}; run in {result.run_dir}"
        + (
            ""
            if tensorboard_installed()
            else " (metrics.jsonl only: pip install tensorboard for TensorBoard events)"
        )
    )
    return 0
