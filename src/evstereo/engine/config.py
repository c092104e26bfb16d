"""The experiment configuration: model, loss, data, optimiser and training run, one YAML file.

Example (``configs/demo.yaml``)::

    name: demo
    seed: 0
    model: {preset: small}
    data: {root: data/demo, crop: [96, 128], representation: {num_events: 60000}}
    optim: {lr: 1.0e-3}
    train: {epochs: 30, batch_size: 4}

Every section is a typed dataclass (:mod:`evstereo.config`): unknown keys and wrong types are errors
that name the key, and ``--set optim.lr=2e-4`` style overrides apply on top. The resolved config is
saved beside every checkpoint.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Literal

from evstereo.config import ConfigError, load_yaml
from evstereo.data import DataConfig
from evstereo.losses import LossConfig
from evstereo.models import ModelConfig


@dataclass(frozen=True)
class OptimConfig:
    """Adam with the paper's schedule: linear warm-up for ``warmup_epochs``, then cosine annealing.

    Attributes:
        lr: peak learning rate (5e-4: Concentration Net's DSEC config).
        betas, weight_decay: Adam's (0.9, 0.999) and L2 weight decay 1e-4 (paper).
        warmup_epochs: linear warm-up length (paper: 3); fractions allowed.
        min_lr_ratio: the learning rate at the end of the cosine, as a fraction of ``lr``.
        grad_clip: clip the global gradient norm to this value; ``None``: no clipping.
    """

    lr: float = 5e-4
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 1e-4
    warmup_epochs: float = 3.0
    min_lr_ratio: float = 0.0
    grad_clip: float | None = None

    def __post_init__(self) -> None:
        if not self.lr > 0:
            raise ConfigError(f"optim.lr must be > 0, got {self.lr}")
        if self.warmup_epochs < 0:
            raise ConfigError(f"optim.warmup_epochs must be >= 0, got {self.warmup_epochs}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ConfigError(f"optim.grad_clip must be > 0 or null, got {self.grad_clip}")
        if not all(0.0 <= beta < 1.0 for beta in self.betas):
            raise ConfigError(f"optim.betas must be two numbers in [0, 1), got {list(self.betas)}")
        if self.weight_decay < 0:
            raise ConfigError(f"optim.weight_decay must be >= 0, got {self.weight_decay}")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ConfigError(f"optim.min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")


@dataclass(frozen=True)
class TrainConfig:
    """How long and where to train, how often to log, validate and save.

    Attributes:
        epochs: passes over the training split (paper: 100).
        batch_size: samples per optimiser step over all processes (paper: 16); each of the
            ``torchrun`` processes loads ``batch_size / world_size``.
        max_steps: stop after this many optimiser steps (and end the cosine there); ``None``:
            ``epochs`` full passes.
        time_budget_s: stop (with a checkpoint) once training has run this long; ``None``: no limit.
        device: ``auto``, ``cpu``, ``cuda`` or ``cuda:N``.
        amp: mixed precision on CUDA: ``auto`` (bfloat16 where supported), ``bf16``, ``fp16``, ``off``.
            Always off on CPU.
        log_every_steps: a line of metrics.jsonl / TensorBoard every this many steps.
        val_every_epochs: validate on ``data.val_split`` every this many epochs (0: never).
        checkpoint_every_steps: also save ``last.pt`` every this many steps (0: only per epoch).
        keep_epoch_checkpoints: keep ``epoch_NNN.pt`` of every epoch besides ``last.pt`` / ``best.pt``.
        val_batch_size: batch size of validation.
        progress: show a progress bar.
    """

    epochs: int = 100
    batch_size: int = 16
    max_steps: int | None = None
    time_budget_s: float | None = None
    device: str = "auto"
    amp: Literal["auto", "bf16", "fp16", "off"] = "auto"
    log_every_steps: int = 10
    val_every_epochs: int = 1
    checkpoint_every_steps: int = 0
    keep_epoch_checkpoints: bool = False
    val_batch_size: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "log_every_steps", "val_batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("val_every_epochs", "checkpoint_every_steps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"train.{name} must be >= 0 (0: never), got {getattr(self, name)}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ConfigError(f"train.max_steps must be >= 1 or null, got {self.max_steps}")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ConfigError(f"train.time_budget_s must be > 0 or null, got {self.time_budget_s}")
        if self.amp not in ("auto", "bf16", "fp16", "off"):
            raise ConfigError(f"train.amp must be auto, bf16, fp16 or off, got {self.amp!r}")


@dataclass(frozen=True)
class ExperimentConfig:
    """Everything a training run needs; saved as ``config.yaml`` in the run directory."""

    name: str = "evstereo"
    seed: int = 0
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def load_experiment(path: str | os.PathLike, overrides: list[str] | tuple[str, ...] = ()) -> ExperimentConfig:
    """Read an experiment YAML and apply ``key=value`` overrides; errors name the file and key."""
    return load_yaml(ExperimentConfig, path, overrides)
