"""Events in a NumPy ``.npz``: arrays ``x, y, t, p`` plus scalars ``height, width``."""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np

from evstereo.events.container import Events, EventsError, check_own_sensor_size
from evstereo.events.dsec_h5 import EventFileError, check_regular_file
from evstereo.io_utils import atomic_output
from evstereo.limits import MAX_IMAGE_SIDE, available_memory_bytes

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
    path = check_regular_file(path)
    with open(path, "rb") as f:
        signature = f.read(4)
    if not signature:
        raise EventFileError(f"{path}: empty file (0 bytes), not an .npz")
    if signature not in _ZIP_SIGNATURES:
        raise EventFileError(f"{path}: not an .npz file (no zip signature: {signature!r})")
    check_npz_sizes(path)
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
            elif "height" in data.files and "width" in data.files:
                own = (_size(data, "height", path), _size(data, "width", path))
                check_own_sensor_size(path, own, (height, width), "its 'height'/'width' entries")
            arrays = [data[k] for k in NPZ_KEYS]
    except (EventsError, FileNotFoundError):
        raise
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise EventFileError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from exc
    return Events.from_arrays(*arrays, height, width, on_outside="drop", source=str(path))


def check_npz_sizes(path: Path) -> None:
    """Refuse an ``.npz`` whose array headers declare what cannot be events, before any is inflated.

    From the headers alone: no array may claim more elements than its member holds bytes for (a
    header that claims 2**40 elements would make NumPy allocate them before reading); ``x, y, t,
    p`` must be 1-D and of one length, ``height`` and ``width`` one number each (a 4 MB file can
    deflate to gigabytes in any member); and together (the arrays that are read) they must fit the
    memory available.
    """
    shapes = _declared_shapes(path)
    lengths = {}
    for name, (shape, _) in shapes.items():
        if name in NPZ_KEYS:
            if len(shape) != 1:
                raise EventsError(f"{path}: array {name!r} has shape {shape}, expected one dimension (N,)")
            lengths[name] = shape[0]
        elif name in ("height", "width") and shape != ():
            raise EventsError(f"{path}: '{name}' must be one integer, its header declares shape {shape}")
    if len(set(lengths.values())) > 1:
        raise EventsError(f"{path}: arrays x, y, t, p must be of one length, their headers declare {lengths}")
    declared = sum(claimed for name, (_, claimed) in shapes.items() if name in (*NPZ_KEYS, "height", "width"))
    available = available_memory_bytes()
    if available is not None and declared > available:
        raise EventsError(
            f"{path}: its arrays declare {declared:,} bytes, and {available:,} bytes of memory are "
            "available (MemAvailable; nothing was inflated)"
        )


def _declared_shapes(path: Path) -> dict[str, tuple[tuple, int]]:
    """``{array name: (shape, bytes)}`` from the ``.npy`` headers of the archive's members."""
    shapes = {}
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                with archive.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    read_header = (
                        np.lib.format.read_array_header_1_0
                        if version == (1, 0)
                        else np.lib.format.read_array_header_2_0
                    )
                    shape, _, dtype = read_header(member)
                claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
                name = info.filename.removesuffix(".npy")
                shapes[name] = (tuple(shape), claimed)
                if claimed > info.file_size:
                    raise EventsError(
                        f"{path}: array {name!r} claims shape {shape} ({claimed:,} bytes) but its member "
                        f"holds {info.file_size:,} bytes; the file is damaged"
                    )
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as exc:
        if isinstance(exc, EventsError):
            raise
        raise EventFileError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from exc
    return shapes


def _size(data, key: str, path: Path) -> int:
    value = data[key]
    if value.shape != () or value.dtype.kind not in "iu":
        raise EventsError(f"{path}: '{key}' must be one integer, got {value.dtype} {value.shape}")
    if not 1 <= int(value) <= MAX_IMAGE_SIDE:
        raise EventsError(f"{path}: '{key}' is {int(value)}, expected 1 to {MAX_IMAGE_SIDE} pixels")
    return int(value)
