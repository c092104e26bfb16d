"""Shared fixtures: the real data fixtures in ``../shared/data`` and small event sets."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from evstereo.events import Events

REPO_ROOT = Path(__file__).resolve().parents[1]


NO_CUDA = "no CUDA device here: the GPU cases run where torch.cuda.is_available()"

#: The devices and dtypes every operator is tested on (``device_dtype``); CUDA cases skip on a CPU.
DEVICE_DTYPES = [
    pytest.param(("cpu", torch.float64), id="cpu-float64"),
    pytest.param(("cpu", torch.float32), id="cpu-float32"),
    pytest.param(("cpu", torch.bfloat16), id="cpu-bfloat16"),
    pytest.param(
        ("cuda", torch.float32),
        id="cuda-float32",
        marks=pytest.mark.skipif(not torch.cuda.is_available(), reason=NO_CUDA),
    ),
    pytest.param(
        ("cuda", torch.bfloat16),
        id="cuda-bfloat16",
        marks=pytest.mark.skipif(not torch.cuda.is_available(), reason=NO_CUDA),
    ),
]


@pytest.fixture(params=DEVICE_DTYPES)
def device_dtype(request) -> tuple[torch.device, torch.dtype]:
    """(device, dtype) to run an operator on; compare against a float64 CPU reference with
    :func:`dtype_tolerance`."""
    name, dtype = request.param
    return torch.device(name), dtype


def dtype_tolerance(dtype: torch.dtype) -> float:
    """Absolute tolerance, relative to the reference's magnitude, for results computed in ``dtype``."""
    return {torch.float64: 1e-10, torch.float32: 1e-5, torch.bfloat16: 2e-2}[dtype]


def shared_data_dir() -> Path:
    """``$EVSTEREO_SHARED_DATA`` or ``../shared/data`` beside the repository."""
    return Path(os.environ.get("EVSTEREO_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def tiny_tree(tmp_path_factory) -> Path:
    """A synthetic ``tiny`` data set (DSEC layout), generated once per test session."""
    from evstereo.synthetic import generate

    return generate("tiny", tmp_path_factory.mktemp("synthetic") / "tiny", seed=0, workers=1, progress=False)


@pytest.fixture(scope="session")
def mvsec_tree(tiny_tree, tmp_path_factory) -> Path:
    """The ``tiny`` data set written in MVSEC's layout (``synth --layout mvsec``)."""
    from evstereo.synthetic.layouts import convert_tree

    return convert_tree(tiny_tree, tmp_path_factory.mktemp("layouts") / "mvsec", "mvsec")


@pytest.fixture(scope="session")
def m3ed_tree(tiny_tree, tmp_path_factory) -> Path:
    """The ``tiny`` data set written in M3ED's layout (``synth --layout m3ed``)."""
    from evstereo.synthetic.layouts import convert_tree

    return convert_tree(tiny_tree, tmp_path_factory.mktemp("layouts") / "m3ed", "m3ed")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    root = shared_data_dir()
    if not root.is_dir():
        pytest.skip(f"real data fixtures not found at {root} (set EVSTEREO_SHARED_DATA)")
    return root


def random_events(n: int, height: int, width: int, seed: int = 0, duration_us: int = 50_000) -> Events:
    """``n`` uniformly random events, sorted, with repeated timestamps and repeated pixels."""
    rng = np.random.default_rng(seed)
    t = np.sort(rng.integers(0, duration_us, n)).astype(np.int64)
    return Events.from_arrays(
        rng.integers(0, width, n), rng.integers(0, height, n), t, rng.integers(0, 2, n), height, width
    )


@pytest.fixture(scope="session")
def untrained_checkpoint(tiny_tree, tmp_path_factory) -> Path:
    """A real checkpoint of the ``tiny`` config (fresh weights, no training): fast to make."""
    from evstereo.config import to_dict
    from evstereo.experiment.checkpoint import save_checkpoint
    from evstereo.experiment.config import load_experiment
    from evstereo.models import create_model
    from evstereo.training.trainer import resolve

    config = resolve(load_experiment(REPO_ROOT / "configs" / "tiny.yaml", [f"data.root={tiny_tree}"]))
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("untrained") / "untrained.pt"
    return save_checkpoint(path, config=to_dict(config), model=create_model(config.model))


def folder_state(folder: Path) -> dict:
    """Every path under ``folder``: files (and links, FIFOs, devices) with their kind, size and
    modification time, folders by name (to tell that nothing was created, changed or removed there)."""
    if not folder.exists():
        return {}
    return {  # links by their own status: a link to /dev/null does not change when the device is written
        p: "folder"
        if p.is_dir() and not p.is_symlink()
        else (p.lstat().st_mode, p.lstat().st_size, p.lstat().st_mtime_ns)
        for p in folder.rglob("*")
    }


def swap_neighbours_in_one_millisecond(path: Path) -> int:
    """Swap two neighbouring timestamps of one millisecond in a DSEC ``events.h5``; ``ms_to_idx`` and the
    first and last timestamps stay right. Returns the index of the second one (the first out of order)."""
    import h5py

    with h5py.File(path, "r+") as f:
        t = f["events/t"][:]
        i = next(
            i for i in range(len(t) // 2, len(t) - 1) if t[i] < t[i + 1] and t[i] // 1000 == t[i + 1] // 1000
        )
        t[[i, i + 1]] = t[[i + 1, i]]
        f["events/t"][...] = t
    return i + 1
