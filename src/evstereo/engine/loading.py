"""Building a trained model from a checkpoint, on any device."""

from __future__ import annotations

import dataclasses
import os

import torch

from evstereo.config import ConfigError
from evstereo.data import RepresentationConfig
from evstereo.engine.checkpoint import CheckpointError, load_checkpoint, load_model_weights
from evstereo.engine.config import ExperimentConfig, check_input_channels, saved_experiment
from evstereo.models import create_model


def load_trained_model(
    path: str | os.PathLike, device: torch.device | str = "cpu", inference: str | None = None
) -> tuple[torch.nn.Module, ExperimentConfig, dict]:
    """The model of a checkpoint in eval mode, its experiment config and the checkpoint's metrics.

    Args:
        path: a checkpoint written by ``evstereo train``.
        device: where to put the model.
        inference: ``"soft"``, ``"local"`` or ``"wta"`` (:data:`~evstereo.models.disparity.ESTIMATORS`)
            to override how disparity is read from the costs at eval.

    Raises:
        CheckpointError: unreadable file, a config this version cannot read, or weights that do not
            fit the model the config describes (the message says what differs).
    """
    state = load_checkpoint(path)
    try:
        config = saved_experiment(state["config"])
    except ConfigError as exc:
        raise CheckpointError(
            f"{path}: its config does not fit this evstereo version "
            f"(checkpoint from evstereo {state.get('evstereo_version', 'unknown')}): {exc}"
        ) from exc
    model_config = (
        config.model if inference is None else dataclasses.replace(config.model, inference=inference)
    )
    model = create_model(model_config)
    load_model_weights(model, state, path)
    return model.to(device).eval(), config, state.get("metrics", {})


def load_for_prediction(
    path: str | os.PathLike,
    device: torch.device | str = "cpu",
    inference: str | None = None,
    representation: dict | None = None,
) -> tuple[torch.nn.Module, ExperimentConfig, RepresentationConfig]:
    """What ``predict`` and the stream run: the model of a checkpoint in eval mode
    (:func:`load_trained_model`), its experiment config and its representation config with
    ``representation``'s changes (``{"window": "time", "window_us": 50000}``, say).

    Raises:
        CheckpointError: as :func:`load_trained_model`.
        ConfigError: changes that make an impossible representation, or one whose number of MES
            channels the model was not built for.
    """
    model, config, _ = load_trained_model(path, device, inference)
    rep = dataclasses.replace(config.data.representation, **(representation or {}))
    check_input_channels(config.model, rep)
    return model, config, rep
