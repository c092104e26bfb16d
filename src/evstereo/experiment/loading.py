"""Building a trained model from a checkpoint, on any device."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import torch

from evstereo.config import ConfigError
from evstereo.experiment.checkpoint import (
    CHECKPOINT_FORMAT,
    CheckpointError,
    load_checkpoint,
    load_model_weights,
)
from evstereo.experiment.config import ExperimentConfig, saved_experiment
from evstereo.io_utils import atomic_output, check_output_path
from evstereo.limits import LimitError, check_memory
from evstereo.models import ModelConfig, create_model
from evstereo.models.pretrained import resolve_model_file

#: Bytes per parameter: float32 weights to run a model; training adds the gradient and Adam's two moments.
BYTES_PER_PARAMETER = {"inference": 4, "training": 16}


def check_model_memory(model: ModelConfig, what: str, use: str = "inference") -> int:
    """Refuse a model whose parameters need more memory than the machine has available now.

    The model is built on PyTorch's ``meta`` device (shapes only, nothing allocated) to count its
    parameters; widths within the bounds of ``check_model_bounds`` can still ask for tens of GB.

    Args:
        what: the config or checkpoint, for the message.
        use: ``"inference"`` or ``"training"`` (:data:`BYTES_PER_PARAMETER`).

    Returns:
        the number of parameters.

    Raises:
        LimitError: naming ``what``, the parameter count and the memory.
    """
    with torch.device("meta"):
        count = sum(parameter.numel() for parameter in create_model(model).parameters())
    check_memory(count * BYTES_PER_PARAMETER[use], f"{what}: {use} of a model of {count:,} parameters")
    return count


def load_trained_model(
    path: str | os.PathLike, device: torch.device | str = "cpu", inference: str | None = None
) -> tuple[torch.nn.Module, ExperimentConfig, dict]:
    """The model of a checkpoint in eval mode, its experiment config and the checkpoint's metrics.

    Args:
        path: a checkpoint written by ``evstereo train``, or a shipped model's name
            (:mod:`evstereo.models.pretrained`: ``"small-synthetic"``).
        device: where to put the model.
        inference: ``"soft"``, ``"local"`` or ``"wta"`` (:data:`~evstereo.models.disparity.ESTIMATORS`)
            to override how disparity is read from the costs at eval.

    Raises:
        UnknownModelError: no such file and no shipped model of that name (listing the shipped ones).
        CheckpointError: unreadable file, a config this version cannot read, or weights that do not
            fit the model the config describes (the message says what differs).
    """
    path = resolve_model_file(path)
    state = load_checkpoint(path)
    model, config = model_of_checkpoint(state, path, inference)
    return model.to(device).eval(), config, state.get("metrics", {})


def model_of_checkpoint(
    state: dict, path: str | os.PathLike, inference: str | None = None
) -> tuple[torch.nn.Module, ExperimentConfig]:
    """The model (on the CPU) and experiment config of a checkpoint read by :func:`load_checkpoint`
    from ``path`` (named in errors); raises :class:`CheckpointError` as :func:`load_trained_model`."""
    try:
        config = saved_experiment(state["config"])
    except LimitError as exc:
        raise CheckpointError(f"{path}: its config is refused: {exc}") from exc
    except ConfigError as exc:
        raise CheckpointError(
            f"{path}: its config does not fit this evstereo version "
            f"(checkpoint from evstereo {state.get('evstereo_version', 'unknown')}): {exc}"
        ) from exc
    model_config = (
        config.model if inference is None else dataclasses.replace(config.model, inference=inference)
    )
    check_model_memory(model_config, str(path))
    model = create_model(model_config)
    load_model_weights(model, state, path)
    return model, config


def export_weights(checkpoint: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Write the model of ``checkpoint`` to ``out`` without its training state (what the package ships).

    The file is a checkpoint (:data:`~evstereo.experiment.checkpoint.CHECKPOINT_FORMAT`) with the
    config, the weights, the step and the metrics, and no optimiser, schedule or RNG states: every
    command that takes a checkpoint reads it, ``train --resume`` does not. The config keeps no path
    of the machine it was trained on (``data.root`` and ``data.cache_dir`` are emptied; ``evaluate
    --data`` gives the data). Written atomically.

    Raises:
        UnknownModelError, CheckpointError: as :func:`load_trained_model` (the weights are checked
            against the model their config builds before anything is written).
        OSError: ``out`` cannot be written (checked first: a folder, a link, a FIFO or a device).
    """
    check_output_path(out, "file")
    source = resolve_model_file(checkpoint)
    state = load_checkpoint(source)
    model_of_checkpoint(state, source)  # the weights fit the model their config builds
    config = {**state["config"]}
    config["data"] = {**config.get("data", {}), "root": "", "cache_dir": ""}
    weights = {
        "format": CHECKPOINT_FORMAT,
        "evstereo_version": state.get("evstereo_version", "unknown"),
        "config": config,
        "model": {key.removeprefix("module."): value for key, value in state["model"].items()},
        "step": int(state.get("step", 0)),
        "metrics": dict(state.get("metrics") or {}),
    }
    out = Path(out)
    with atomic_output(out) as tmp, open(tmp, "wb") as f:
        torch.save(weights, f)
    return out
