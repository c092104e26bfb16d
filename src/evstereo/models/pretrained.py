"""Weights shipped inside the package, by name: ``small-synthetic`` (docs/weights.md, its model card).

A shipped model is a weights file in ``evstereo/models/weights/``: a checkpoint without training state
(``evstereo export CHECKPOINT --weights OUT.pt`` writes one), read as safely as any checkpoint (only
tensors, numbers, strings and plain containers). Wherever a command takes a checkpoint it takes a
shipped model's name instead:

>>> shipped_names()
('small-synthetic',)
>>> model = load_pretrained("small-synthetic")
>>> model.config.preset, model.training
('small', False)
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import torch

from evstereo.config import from_dict
from evstereo.errors import EvstereoError
from evstereo.models.config import ModelConfig
from evstereo.models.evmgdispnet import EVMGDispNet

#: name -> file in ``evstereo/models/weights``.
SHIPPED = {"small-synthetic": "small-synthetic.pt"}


class UnknownModelError(EvstereoError, ValueError):
    """A name that is neither a file nor a shipped model."""


def shipped_names() -> tuple[str, ...]:
    return tuple(SHIPPED)


def shipped_path(name: str) -> Path:
    """The weights file of the shipped model ``name``.

    Raises:
        UnknownModelError: ``name`` is not a shipped model (the message lists those that are).
    """
    if name not in SHIPPED:
        raise UnknownModelError(f"{name!r} is not a shipped model; shipped models: {', '.join(SHIPPED)}")
    return Path(os.fspath(resources.files("evstereo") / "models" / "weights" / SHIPPED[name]))


def resolve_model_file(name_or_path: str | os.PathLike) -> Path:
    """The checkpoint a command was given: an existing file, else the shipped model of that name.

    Raises:
        UnknownModelError: no such file and no shipped model of that name (listing the shipped ones).
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    if os.fspath(name_or_path) in SHIPPED:
        return shipped_path(os.fspath(name_or_path))
    raise UnknownModelError(
        f"checkpoint not found: {name_or_path} (not a file, nor a shipped model: {', '.join(SHIPPED)})"
    )


def load_pretrained(name: str, device: torch.device | str = "cpu", inference: str | None = None):
    """The shipped model ``name`` in eval mode on ``device`` (an :class:`~evstereo.models.EVMGDispNet`).

    Args:
        inference: override how disparity is read from the costs (``"soft"``, ``"local"``, ``"wta"``).

    Raises:
        UnknownModelError: ``name`` is not a shipped model (listing those that are).
    """
    state = torch.load(shipped_path(name), map_location="cpu", weights_only=True)
    settings = dict(state["config"]["model"])
    if inference is not None:
        settings["inference"] = inference
    model = EVMGDispNet(from_dict(ModelConfig, settings, "model").resolved())
    model.load_state_dict(state["model"])
    return model.to(device).eval()
