"""Checkpoints: written atomically, loaded safely onto the CPU, checked against the config that loads them.

A checkpoint is a dict::

    {"format": 2, "evstereo_version": "...", "config": <experiment config dict>,
     "model": <state dict without "module." prefixes>, "optimizer": ..., "scheduler": ...,
     "epoch": int, "step": int, "batch_in_epoch": int, "rng": [{...} per process], "metrics": {...}}

``epoch`` is the epoch in progress and ``batch_in_epoch`` how many of its batches are done, so a
resumed run continues with the next batch.

Loading never runs code from the file: :func:`safe_load` reads with ``torch.load(weights_only=True)``,
which builds only tensors, numbers, strings, ``None`` and plain containers, and refuses anything
else (a pickled object whose ``__reduce__`` would call a function) with a message naming the file.
Every entry is stored in that form: the RNG states of Python, NumPy and torch as tensors and numbers
(format 2; format 1 stored NumPy arrays and is refused).
"""

from __future__ import annotations

import os
import pickle
import random
import re
import warnings
import zipfile
from pathlib import Path

import numpy as np
import torch

import evstereo
from evstereo.config import diff
from evstereo.errors import EvstereoError
from evstereo.io_utils import atomic_output

CHECKPOINT_FORMAT = 2
#: The bytes a zip archive with members starts with (its first local file header).
ZIP_MEMBER_SIGNATURE = b"PK\x03\x04"
_UNSUPPORTED_GLOBAL = re.compile(r"Unsupported global: GLOBAL (\S+)")
#: torch 2.13's wording for a global of a module it never allows (os, posix, subprocess, ...).
_BLOCKED_GLOBAL = re.compile(r"unsupported GLOBAL (\S+) whose module \S+ is blocked")
_UNPICKLER_ERROR = re.compile(r"WeightsUnpickler error:\s*(.+?)(?:\n\s*\n|$)", re.DOTALL)


class CheckpointError(EvstereoError, ValueError):
    """A checkpoint that is missing, unreadable, or made for another configuration or version."""


def unwrap(model: torch.nn.Module) -> torch.nn.Module:
    """The bare model inside DistributedDataParallel / DataParallel / torch.compile wrappers."""
    while True:
        if hasattr(model, "module"):
            model = model.module
        elif hasattr(model, "_orig_mod"):
            model = model._orig_mod
        else:
            return model


def rng_states() -> dict:
    """This process's RNG states: Python, NumPy (global), torch and, where CUDA is in use, its current
    device's, as tensors and numbers only."""
    version, internal, gauss_next = random.getstate()
    kind, keys, position, has_gauss, cached_gaussian = np.random.get_state()  # noqa: NPY002 - the global state other code may draw from
    states = {
        "python": {
            "version": int(version),
            "state": torch.tensor(internal, dtype=torch.int64),
            "gauss_next": gauss_next,
        },
        "numpy": {
            "kind": str(kind),
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "position": int(position),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached_gaussian),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():  # never used: nothing drew from it
        states["cuda"] = torch.cuda.get_rng_state(torch.cuda.current_device())
    return states


def states_of_rank(saved: dict | list, rank: int, world_size: int) -> tuple[dict, str | None]:
    """The states process ``rank`` of ``world_size`` restores from a checkpoint's ``rng`` entry (a
    list, one per process that saved it; or one dict, from one process), and a warning when the
    number of processes changed: then rank ``r`` takes the states of saved rank ``min(r, N - 1)``.
    """
    per_rank = [saved] if isinstance(saved, dict) else list(saved)
    if not per_rank:
        raise TypeError("no RNG states saved")
    warning = None
    if len(per_rank) != world_size:
        warning = (
            f"the RNG states were saved by {len(per_rank)} process(es) and the run resumes with {world_size}: "
            "each process takes those of the saved process of its rank (or the last one); the resumed run "
            "draws other random numbers than an uninterrupted one would"
        )
    return per_rank[min(rank, len(per_rank) - 1)], warning


def cuda_state_for(saved, device_index: int, device_count: int) -> tuple[torch.Tensor | None, str | None]:
    """The CUDA RNG state to restore on device ``device_index`` of ``device_count`` visible devices,
    and a warning when there is none to restore there.

    ``saved``: one device's state (a uint8 tensor) or, from earlier checkpoints, a list of every
    visible device's (``get_rng_state_all``), of which device ``device_index``'s is taken.
    """
    if device_count == 0:
        return None, "the checkpoint holds a CUDA RNG state but no CUDA device is visible: it is not restored"
    if torch.is_tensor(saved):
        return saved, None
    states = list(saved)
    if device_index < len(states):
        return states[device_index], None
    return None, (
        f"the checkpoint holds the CUDA RNG states of {len(states)} device(s), this process runs on device "
        f"{device_index}: its CUDA RNG state is not restored"
    )


def restore_rng_states(
    saved: dict | list, path: str | os.PathLike = "checkpoint", rank: int = 0, world_size: int = 1
) -> None:
    """Set the RNG states that process ``rank`` of ``world_size`` saved (:func:`rng_states`; see
    :func:`states_of_rank` when the number of processes or devices changed: a warning, then the
    closest states). Raises :class:`CheckpointError` naming ``path`` when they are damaged."""
    try:
        states, warning = states_of_rank(saved, rank, world_size)
        python, numpy_state = states["python"], states["numpy"]
        random.setstate((python["version"], tuple(python["state"].tolist()), python["gauss_next"]))
        np.random.set_state(  # noqa: NPY002
            (
                numpy_state["kind"],
                numpy_state["keys"].numpy().astype(np.uint32),
                numpy_state["position"],
                numpy_state["has_gauss"],
                numpy_state["cached_gaussian"],
            )
        )
        torch.set_rng_state(states["torch"])
        cuda = None
        if "cuda" in states:
            count = torch.cuda.device_count() if torch.cuda.is_available() else 0
            index = torch.cuda.current_device() if count else 0
            cuda, cuda_warning = cuda_state_for(states["cuda"], index, count)
            warning = warning or cuda_warning
            if cuda is not None:
                torch.cuda.set_rng_state(cuda, index)
    except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as exc:
        raise CheckpointError(
            f"{path}: the saved RNG states are damaged ({type(exc).__name__}: {exc})"
        ) from exc
    if warning is not None:
        warnings.warn(f"{path}: {warning}", stacklevel=2)


def save_checkpoint(
    path: str | os.PathLike,
    *,
    config: dict,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer | None = None,
    scheduler=None,
    epoch: int = 0,
    step: int = 0,
    batch_in_epoch: int = 0,
    metrics: dict | None = None,
    rng: list[dict] | None = None,
) -> Path:
    """Write a checkpoint atomically: a crash or a full disk leaves the previous file as it was.

    ``rng``: the RNG states of every process of the run, by rank (:func:`rng_states` on each);
    ``None``: this process's."""
    state = {
        "format": CHECKPOINT_FORMAT,
        "evstereo_version": evstereo.__version__,
        "config": config,
        "model": {k: v.detach().cpu() for k, v in unwrap(model).state_dict().items()},
        "optimizer": None if optimizer is None else optimizer.state_dict(),
        "scheduler": None if scheduler is None else scheduler.state_dict(),
        "epoch": int(epoch),
        "step": int(step),
        "batch_in_epoch": int(batch_in_epoch),
        "rng": list(rng) if rng is not None else [rng_states()],
        "metrics": dict(metrics or {}),
    }
    path = Path(path)
    # Through a Python file, a full disk raises OSError(ENOSPC), which atomic_output reports with the
    # path; torch's own file writer would raise an opaque RuntimeError instead.
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        torch.save(state, f)
    return path


def safe_load(path: str | os.PathLike):
    """What ``torch.load`` reads from ``path`` onto the CPU, building only tensors, numbers, strings,
    ``None`` and plain containers: nothing in the file can run code while it loads.

    Raises:
        CheckpointError: naming the file: missing, unreadable, or holding other Python objects.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint not found: {path}")
    if not path.is_file():
        raise CheckpointError(
            f"{path}: is not a regular file (a folder, a FIFO or a device), not a checkpoint"
        )
    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive; a bare pickle is not one
        with open(path, "rb") as f:
            starts_as_zip = f.read(len(ZIP_MEMBER_SIGNATURE)) == ZIP_MEMBER_SIGNATURE
        if starts_as_zip:  # cut short (a copy that stopped, a full disk) or overwritten at its end
            raise CheckpointError(
                f"{path}: a damaged or truncated checkpoint (it starts as the zip archive torch.save writes, "
                f"but the archive cannot be read: {path.stat().st_size:,} bytes, no end of archive)"
            )
        raise CheckpointError(
            f"{path}: not a torch checkpoint (torch.save writes a zip archive; this file is not one)"
        )
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        blocked = _BLOCKED_GLOBAL.search(str(exc))
        if blocked is not None:
            raise CheckpointError(
                f"{path}: refused: would run code ({blocked.group(1)}); evstereo loads only tensors, numbers, "
                "strings and plain containers from a checkpoint"
            ) from None
        found = _UNSUPPORTED_GLOBAL.search(str(exc))
        if found is None:  # random bytes, a truncated pickle
            reason = _UNPICKLER_ERROR.search(str(exc))
            detail = reason.group(1).strip() if reason else type(exc).__name__
            raise CheckpointError(f"{path}: not a readable checkpoint ({detail})") from None
        raise CheckpointError(
            f"{path}: refused: it holds the Python object {found.group(1)!r}, and evstereo loads only tensors, "
            "numbers, strings and plain containers from a checkpoint (so that loading one cannot run code)"
        ) from None
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a corrupt file
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from exc


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Read an evstereo checkpoint with :func:`safe_load`; raises :class:`CheckpointError` naming the file."""
    path = Path(path)
    state = safe_load(path)
    if not isinstance(state, dict) or "model" not in state or "config" not in state:
        raise CheckpointError(f"{path}: not an evstereo checkpoint (no 'model' / 'config' entries)")
    if state.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"{path}: checkpoint format {state.get('format')!r}, this evstereo reads format {CHECKPOINT_FORMAT}"
        )
    return state


#: What a checkpoint needs to continue training from (a weights-only file lacks them).
TRAINING_STATE = ("optimizer", "scheduler", "rng", "epoch", "step", "batch_in_epoch")


def load_resumable_checkpoint(path: str | os.PathLike) -> dict:
    """:func:`load_checkpoint`, refusing a file without the training state that a resume needs
    (a weights-only file of ``evstereo export --weights`` or a shipped model put in as ``last.pt``)."""
    state = load_checkpoint(path)
    missing = [key for key in TRAINING_STATE if state.get(key) is None]
    if missing:
        raise CheckpointError(
            f"{path}: holds no training state to resume from (no {', '.join(repr(k) for k in missing)}): "
            "a weights-only file (evstereo export --weights); start a new run, or restore the run's last.pt"
        )
    return state


def check_config(state: dict, config: dict, path: str | os.PathLike, ignore: tuple[str, ...] = ()) -> None:
    """Raise :class:`CheckpointError` listing every setting where the checkpoint's config differs.

    Args:
        ignore: dotted keys allowed to differ (``"data.root"`` when the data moved).
    """
    differences = [d for d in diff(state["config"], config) if d.split(":", 1)[0] not in ignore]
    if differences:
        raise CheckpointError(
            f"{path}: checkpoint was written with another configuration "
            f"(checkpoint != expected): {'; '.join(differences)}"
        )


def load_model_weights(model: torch.nn.Module, state: dict, path: str | os.PathLike) -> None:
    """Load ``state["model"]`` strictly; a mismatch names the missing and unexpected keys."""
    if not isinstance(state["model"], dict) or not all(torch.is_tensor(v) for v in state["model"].values()):
        raise CheckpointError(f"{path}: its 'model' entry is not a state dict of tensors")
    weights = {k.removeprefix("module."): v for k, v in state["model"].items()}
    version = state.get("evstereo_version", "unknown")
    expected = unwrap(model).state_dict()
    wrong_shape = [
        f"{k} {tuple(v.shape)} != {tuple(expected[k].shape)}"
        for k, v in weights.items()
        if k in expected and v.shape != expected[k].shape
    ]
    if wrong_shape:
        raise CheckpointError(
            f"{path}: weights do not fit this model (checkpoint from evstereo {version}); "
            f"shapes (checkpoint != model): {wrong_shape[:3]}"
        )
    result = unwrap(model).load_state_dict(weights, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise CheckpointError(
            f"{path}: weights do not fit this model (checkpoint from evstereo {version}, this is "
            f"{evstereo.__version__}); missing: {result.missing_keys[:5]}, unexpected: {result.unexpected_keys[:5]}"
        )
