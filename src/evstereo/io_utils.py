"""Safe file output: atomic writes, strict JSON, leftover temporaries, output paths checked up front.

A file written through :func:`atomic_output` appears complete under its final name, or not at all.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

#: errno values of a write that failed for want of space (a full disk, a full quota).
NO_SPACE_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success fsync it and rename it onto ``path``.

    On any exception (a full disk, a crash inside the block, Ctrl-C) the temporary file is removed
    and ``path`` keeps its previous content, if it had one.

    Args:
        path: the final file.
        suffix: suffix of the temporary file (default: that of ``path``, so that writers that look
            at the extension, such as ``cv2.imwrite`` or ``np.save``, behave the same).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=path.suffix if suffix is None else suffix, dir=path.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give the final file the usual mode
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if exc.errno in NO_SPACE_ERRNOS:
            raise OSError(
                exc.errno, "no space left on device; the previous file, if any, is unchanged", str(path)
            ) from exc
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def remove_leftover_temporaries(folder: str | os.PathLike, names: Iterable[str]) -> list[Path]:
    """Delete the temporary files that :func:`atomic_output` left beside ``folder/NAME`` when its
    process was killed (``.NAME.<8 random characters><suffix>``); returns what was removed. A name may hold glob
    wildcards (``"*.pt"``).

    Call it only while no other process writes these files (under the folder's lock).
    """
    folder = Path(folder)
    removed = []
    for name in names:
        suffix = Path(name).suffix
        for leftover in folder.glob(f".{name}.*{suffix}"):
            if leftover.is_file() and not leftover.is_symlink():
                leftover.unlink(missing_ok=True)
                removed.append(leftover)
    return removed


def json_safe(value):
    """``value`` with every NaN or infinite float (nested in dicts, lists, tuples) replaced by None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:  # numpy / torch scalars
        return json_safe(value.item())
    return value


def json_text(value, **kwargs) -> str:
    """Strict JSON of ``value``: NaN and infinities become ``null``, never the non-standard ``NaN``."""
    return json.dumps(json_safe(value), allow_nan=False, **kwargs)


def check_output_path(path: str | os.PathLike, kind: str = "folder") -> Path:
    """Fail now, not after the work, when ``path`` cannot be written.

    Args:
        path: the folder (``kind="folder"``) or file (``kind="file"``) a command will write.

    Raises:
        OSError: naming the path: it exists as the other kind, a parent is a file, or the nearest
            existing folder is not writable.
    """
    path = Path(path)
    if kind not in ("folder", "file"):
        raise ValueError(f"kind must be 'folder' or 'file', got {kind!r}")
    if path.exists():
        if kind == "folder" and not path.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, "exists and is not a folder", str(path))
        if kind == "file" and path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    existing = path if kind == "folder" and path.is_dir() else path.parent
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise NotADirectoryError(
            errno.ENOTDIR, f"cannot write {path}: it is a file, not a folder", str(existing)
        )
    if not os.access(existing, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, f"cannot write {path}: folder not writable", str(existing))
    return path
