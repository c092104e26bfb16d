"""Weights shipped inside the package, by name: ``small-synthetic`` (docs/weights.md, its model card).

A shipped model is a weights file in ``evstereo/models/weights/``: a checkpoint without training state
(``evstereo export CHECKPOINT --weights OUT.pt`` writes one), read as safely as any checkpoint (only
tensors, numbers, strings and plain containers). Each shipped file's SHA-256 is kept here and checked
whenever the file is used (:func:`shipped_path`): a damaged or replaced file is refused by name, never
loaded. Wherever a command takes a checkpoint it takes a shipped model's name instead:

>>> shipped_names()
('small-synthetic',)
>>> model = load_pretrained("small-synthetic")
>>> model.config.preset, model.training
('small_guided', False)
"""

from __future__ import annotations

import hashlib
import os
from importlib import resources
from pathlib import Path

import torch

from evstereo.config import from_dict, quoted
from evstereo.errors import EvstereoError
from evstereo.models.config import ModelConfig
from evstereo.models.evmgdispnet import EVMGDispNet

#: name -> file in ``evstereo/models/weights``.
SHIPPED = {"small-synthetic": "small-synthetic.pt"}
#: name -> SHA-256 of its file, as shipped (a new weights file needs its digest here).
SHIPPED_SHA256 = {"small-synthetic": "f6d84ac932e9e92d09e243dc8221b6029b29d9d251fcb9d48aca22e270f36be4"}


class UnknownModelError(EvstereoError, ValueError):
    """A name that is neither a file nor a shipped model."""


class DamagedWeightsError(EvstereoError, ValueError):
    """A shipped weights file whose SHA-256 is not the one shipped: damaged or replaced."""


def sha256_of(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def verify_shipped(name: str, path: Path) -> Path:
    """``path`` when its SHA-256 is the one shipped for ``name``; else :class:`DamagedWeightsError`."""
    found = sha256_of(path)
    if found != SHIPPED_SHA256[name]:
        raise DamagedWeightsError(
            f"{path}: the shipped weights {name!r} are damaged or were replaced (SHA-256 {found[:16]}..., "
            f"shipped {SHIPPED_SHA256[name][:16]}...); reinstall evstereo"
        )
    return path


def shipped_names() -> tuple[str, ...]:
    return tuple(SHIPPED)


def shipped_path(name: str) -> Path:
    """The weights file of the shipped model ``name``.

    Raises:
        UnknownModelError: ``name`` is not a shipped model (the message lists those that are).
        DamagedWeightsError: the file's SHA-256 is not the one shipped.
    """
    if name not in SHIPPED:
        raise UnknownModelError(
            f"{quoted(name)} is not a shipped model; shipped models: {', '.join(SHIPPED)}"
        )
    path = Path(os.fspath(resources.files("evstereo") / "models" / "weights" / SHIPPED[name]))
    return verify_shipped(name, path)


def resolve_model_file(name_or_path: str | os.PathLike) -> Path:
    """The checkpoint a command was given: an existing file, else the shipped model of that name.

    Raises:
        UnknownModelError: no such file and no shipped model of that name (listing the shipped ones).
    """
    path = Path(name_or_path)
    if path.exists():  # a folder or a FIFO is the loader's to refuse, by name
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
