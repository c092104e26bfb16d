"""Events in a NumPy ``.npz``: arrays ``x, y, t, p`` plus scalars ``height, width``."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from evstereo.events.container import Events, EventsError
from evstereo.events.dsec_h5 import EventFileError
from evstereo.io_utils import atomic_output

NPZ_KEYS = ("x", "y", "t", "p")
_ZIP_SIGNATURES = (b"PK\x03\x04", b"PK\x05\x06")  # a zip with members, an empty zip


def write_npz(path: str | os.PathLike, events: Events, compress: bool = True) -> Path:
    """Write ``events`` to ``path`` (atomically); ``t`` is stored as int64 µs, ``p`` as 0/1."""
    path = Path(path)
    save = np.savez_compressed if compress else np.savez
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as f:
            save(
                f,
                x=events.x,
                y=events.y,
                t=events.t,
                p=events.p,
                height=np.int64(events.height),
                width=np.int64(events.width),
            )
    return path


def read_npz(path: str | os.PathLike, height: int | None = None, width: int | None = None) -> Events:
    """Read events from an ``.npz`` with arrays ``x, y, t, p`` (``p`` in 0/1 or -1/+1).

    The sensor size comes from ``height`` / ``width`` arguments, else from the file's ``height`` and
    ``width`` entries; events outside it are dropped and counted.
    """
    path = Path(path)
    if path.is_file():
        with open(path, "rb") as f:
            signature = f.read(4)
        if not signature:
            raise EventFileError(f"{path}: empty file (0 bytes), not an .npz")
        if signature not in _ZIP_SIGNATURES:
            raise EventFileError(f"{path}: not an .npz file (no zip signature: {signature!r})")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in NPZ_KEYS if k not in data.files]
            if missing:
                raise EventsError(f"{path}: missing array {missing[0]!r} (has {sorted(data.files)})")
            if height is None or width is None:
                if "height" not in data.files or "width" not in data.files:
                    raise EventsError(f"{path}: no 'height'/'width' entries; pass the sensor size explicitly")
                height = _size(data, "height", path) if height is None else height
                width = _size(data, "width", path) if width is None else width
            arrays = [data[k] for k in NPZ_KEYS]
    except (EventsError, FileNotFoundError):
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise EventFileError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from exc
    return Events.from_arrays(*arrays, height, width, on_outside="drop", source=str(path))


def _size(data, key: str, path: Path) -> int:
    value = data[key]
    if value.shape != () or value.dtype.kind not in "iu":
        raise EventsError(f"{path}: '{key}' must be one integer, got {value.dtype} {value.shape}")
    return int(value)
