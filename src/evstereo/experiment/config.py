"""The experiment configuration: model, loss, data, optimiser and training run, one YAML file.

A file lists only what differs from the defaults (which are the paper's DSEC recipe); for example
the packaged ``configs/tiny.yaml`` reads, without its comments:

>>> from importlib import resources
>>> text = resources.files("evstereo").joinpath("configs/tiny.yaml").read_text()
>>> for line in text.splitlines():
...     if line and not line.startswith("#"):
...         print(line)
name: tiny
model:
  preset: small
data:
  root: data/tiny
  train_split: "ablation_train:-indoor"
  val_split: "ablation_val:-indoor"
  test_split: "test:-indoor"
  crop: null
  num_workers: 0
  representation:
    num_events: 2000
optim:
  lr: 1.0e-3
  warmup_epochs: 0.5
train:
  epochs: 2
  batch_size: 1
  device: cpu
  log_every_steps: 1
  progress: false

Every section is a typed dataclass (:mod:`evstereo.config`): unknown keys and wrong types are errors
that name the key, and ``--set optim.lr=2e-4`` style overrides apply on top. :func:`resolve` fills
in what the sections derive from each other, each from its one owner: the model preset's fields,
``model.num_channels`` from ``data.representation.num_channels`` and ``data.pad_multiple`` from the
model (``EVMGDispNet.size_multiple``). The disparity range is ``model.max_disparity`` alone. The
resolved config is saved beside every checkpoint; :func:`saved_experiment` reads such a config
written by an earlier version.

>>> config = resolve(load_experiment(resources.files("evstereo").joinpath("configs/tiny.yaml")))
>>> config.model.max_disparity, config.model.num_channels, config.data.pad_multiple
(48, 10, 24)
"""

from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass, field
from typing import Literal

from evstereo.config import ConfigError, from_dict, load_yaml
from evstereo.data import DataConfig, RepresentationConfig
from evstereo.limits import MAX_SEED, MAX_STEPS, check_count
from evstereo.losses import LossConfig
from evstereo.models import EVMGDispNet, ModelConfig
from evstereo.models.config import check_model_bounds

#: Settings that are gone, and what replaces them.
REMOVED_SETTINGS = {
    ("loss", "max_disparity"): "the supervised disparity range is the model's: set model.max_disparity",
}
#: Settings added since the first release, with the value that reproduces a run saved before them.
ADDED_SETTINGS = {
    ("optim", "offset_lr_factor"): 1.0,
    ("train", "sync_batchnorm"): False,
    ("train", "accumulate_steps"): 1,
    ("model", "checkpoint_mga"): False,
    ("train", "init_from"): "",
}


@dataclass(frozen=True)
class OptimConfig:
    """Adam with the paper's schedule: linear warm-up for ``warmup_epochs``, then cosine annealing.

    Attributes:
        lr: peak learning rate (5e-4: Concentration Net's DSEC config).
        betas, weight_decay: Adam's (0.9, 0.999) and L2 weight decay 1e-4 (paper).
        warmup_epochs: linear warm-up length (paper: 3); fractions allowed.
        min_lr_ratio: the learning rate at the end of the cosine, as a fraction of ``lr``.
        grad_clip: clip the global gradient norm to this value; ``None``: no clipping.
        offset_lr_factor: the learning rate of the layers that predict sampling offsets (the
            offset/mask convolutions of the deformable convolutions, MGA's sampling-offset
            projections), as a fraction of ``lr``: 0.1, as AANet and the Concentration Net code
            train their deformable convolutions and Deformable DETR its sampling offsets
            (``EVMGDispNet.offset_parameters``). 1.0: one learning rate for every parameter.
    """

    lr: float = 5e-4
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 1e-4
    warmup_epochs: float = 3.0
    min_lr_ratio: float = 0.0
    grad_clip: float | None = None
    offset_lr_factor: float = 0.1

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
        if not self.offset_lr_factor > 0:
            raise ConfigError(f"optim.offset_lr_factor must be > 0, got {self.offset_lr_factor}")


@dataclass(frozen=True)
class TrainConfig:
    """How long and where to train, how often to log, validate and save.

    Attributes:
        epochs: passes over the training split (paper: 100).
        batch_size: samples per optimiser step over all processes (paper: 16); each of the
            ``torchrun`` processes loads ``batch_size / world_size``, in ``accumulate_steps`` passes.
        accumulate_steps: forward/backward passes per optimiser step, their gradients summed (each
            pass's loss divided by this), so that a card with less memory trains the same batch
            (``evstereo plan`` says when). Batch normalisation sees each pass's share only.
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
        sync_batchnorm: with several processes, batch normalisation over the whole batch of
            every process (SyncBatchNorm, as the Concentration Net code trains on 4 GPUs) instead
            of each process's share; no effect in one process.
        init_from: a checkpoint or shipped model's name whose weights a new run starts from
            (``train --init``; weights only: a fresh optimiser and schedule); it must be a model of
            this config's shape. ``""``: fresh weights.
    """

    epochs: int = 100
    batch_size: int = 16
    accumulate_steps: int = 1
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
    sync_batchnorm: bool = True
    init_from: str = ""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "accumulate_steps", "log_every_steps", "val_batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("val_every_epochs", "checkpoint_every_steps"):
            if getattr(self, name) < 0:
                raise ConfigError(f"train.{name} must be >= 0 (0: never), got {getattr(self, name)}")
        if self.batch_size % self.accumulate_steps:
            raise ConfigError(
                f"train.batch_size={self.batch_size} does not split into train.accumulate_steps={self.accumulate_steps} passes"
            )
        if self.max_steps is not None and self.max_steps < 1:
            raise ConfigError(f"train.max_steps must be >= 1 or null, got {self.max_steps}")
        check_count(self.epochs, "train.epochs", MAX_STEPS)
        if self.max_steps is not None:
            check_count(self.max_steps, "train.max_steps", MAX_STEPS)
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

    def __post_init__(self) -> None:
        if self.data.hints.enabled and not self.model.resolved().uses_hints:
            raise ConfigError(
                f"data.hints.probability={self.data.hints.probability} gives training samples hints, but the "
                "model reads none: pick a guided preset (model.preset: small_guided) or set model.hint_cost "
                "/ hint_refinement / hint_hallucination"
            )
        check_count(self.seed, "seed", MAX_SEED, minimum=0)
        check_model_bounds(self.model)


def experiment_from_dict(data: dict | None) -> ExperimentConfig:
    """An :class:`ExperimentConfig` from a plain dict (a YAML file's content).

    Raises:
        ConfigError: naming the key: unknown, of the wrong type, or a removed setting (with what
            replaces it).
    """
    data = data or {}
    _refuse_removed(
        (section, name) for section, values in data.items() if isinstance(values, dict) for name in values
    )
    return from_dict(ExperimentConfig, data)


def _refuse_removed(keys) -> None:
    for key in keys:
        if key in REMOVED_SETTINGS:
            raise ConfigError(f"{'.'.join(key)} is no longer a setting: {REMOVED_SETTINGS[key]}")


def saved_experiment(data: dict) -> ExperimentConfig:
    """The config of a checkpoint or run folder, as this version reads it.

    A config saved by an earlier version may hold removed settings (dropped when they hold what
    replaces them: ``loss.max_disparity`` was always the model's) and lack added ones (set to the
    value that reproduces the saved run, :data:`ADDED_SETTINGS`).

    Raises:
        ConfigError: naming the key, for anything else that does not fit.
    """
    data = copy.deepcopy(data)
    removed = {}
    for section, name in REMOVED_SETTINGS:
        if isinstance(data.get(section), dict) and name in data[section]:
            removed[(section, name)] = data[section].pop(name)
    for (section, name), value in ADDED_SETTINGS.items():
        values = data.setdefault(section, {})
        if isinstance(values, dict):
            values.setdefault(name, value)
    config = from_dict(ExperimentConfig, data)
    saved_range = removed.get(("loss", "max_disparity"))
    if saved_range is not None and saved_range != config.model.resolved().max_disparity:
        raise ConfigError(
            f"loss.max_disparity={saved_range} differs from model.max_disparity="
            f"{config.model.resolved().max_disparity}; {REMOVED_SETTINGS[('loss', 'max_disparity')]}"
        )
    return config


def load_experiment(path: str | os.PathLike, overrides: list[str] | tuple[str, ...] = ()) -> ExperimentConfig:
    """Read an experiment YAML and apply ``key=value`` overrides; errors name the file and key."""
    _refuse_removed(tuple(item.split("=", 1)[0].strip().split(".")) for item in overrides)
    return load_yaml(ExperimentConfig, path, overrides, build=experiment_from_dict)


def check_input_channels(model: ModelConfig, representation: RepresentationConfig) -> None:
    """Raise :class:`ConfigError` when the MES has another number of channels than the network takes."""
    if model.num_channels is not None and model.num_channels != representation.num_channels:
        raise ConfigError(
            f"model.num_channels={model.num_channels} but data.representation.num_channels="
            f"{representation.num_channels}: the network takes the MES it was built for (set only the "
            "representation's)"
        )


def check_pad_multiple(pad_multiple: int) -> None:
    """Raise :class:`ConfigError` unless the data set's padding leaves the model nothing to pad (or is 1)."""
    multiple = EVMGDispNet.size_multiple
    if pad_multiple != 1 and pad_multiple % multiple:
        raise ConfigError(
            f"data.pad_multiple={pad_multiple} is not a multiple of the model's {multiple} (the model would "
            "pad again): leave it unset, or 1 to let the model pad"
        )


def resolve(config: ExperimentConfig) -> ExperimentConfig:
    """The config with everything derived filled in (see the module docstring); what a run saves.

    Raises:
        ConfigError: ``model.num_channels`` set to other than ``data.representation.num_channels``,
            or a ``data.pad_multiple`` that is not a multiple of the model's.
    """
    check_input_channels(config.model, config.data.representation)
    model = dataclasses.replace(config.model, num_channels=config.data.representation.num_channels).resolved()
    pad_multiple = config.data.pad_multiple
    if pad_multiple is None:
        pad_multiple = EVMGDispNet.size_multiple
    check_pad_multiple(pad_multiple)
    data = dataclasses.replace(config.data, pad_multiple=pad_multiple)
    return dataclasses.replace(config, model=model, data=data)
