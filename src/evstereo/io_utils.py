"""Safe file output: atomic writes, strict JSON, leftover temporaries, output paths checked up front.

A file written through :func:`atomic_output` appears complete under its final name, or not at all.
It never replaces anything but a regular file: an existing link, FIFO, device or socket under the
final name is refused (:class:`NotARegularFileError`), so a planted ``--weights /dev/null`` or a
link to a file elsewhere is never written through nor replaced. A full file system is reported as
one ``no space left on device`` error naming the file, whichever library was writing.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from evstereo.errors import EvstereoError

#: errno values of a write that failed for want of space (a full disk, a full quota).
NO_SPACE_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class NotARegularFileError(EvstereoError, OSError):
    """An output path that exists as a link, FIFO, device or socket: refused, never replaced."""


def refuse_non_regular(path: str | os.PathLike) -> None:
    """Raise :class:`NotARegularFileError` naming ``path`` when it exists as anything but a regular
    file or a folder (a link is refused whatever it points to; it is never followed)."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    except NotADirectoryError:
        return  # a parent is a file: check_output_path and make_parents name it
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return
    kind = "a symbolic link" if stat.S_ISLNK(mode) else _special_kind(mode)
    raise NotARegularFileError(
        errno.EEXIST,
        f"exists and is {kind}, not a regular file: refused (it is never replaced or followed)",
        str(path),
    )


class InputFileError(EvstereoError, OSError):
    """A path given to read that is absent, or not a regular file (a folder, a FIFO, a device)."""


def check_input_file(
    path: str | os.PathLike,
    what: str = "file",
    error: type[EvstereoError] = InputFileError,
    max_bytes: int | None = None,
) -> Path:
    """``path`` when it is a regular file (or a link to one) to read; else ``error`` saying what it is.

    Every path the package reads from a user goes through this before it is opened: a FIFO would
    block the read forever and a device (``/dev/zero``) never end it, so neither is ever opened.

    Args:
        what: what the file is for, in the message (``"timestamps file"``).
        error: the exception class to raise (an :class:`~evstereo.errors.EvstereoError`).
        max_bytes: refuse a larger file (for files read whole as text).
    """
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror})") from None
    if stat.S_ISREG(info.st_mode):
        if max_bytes is not None and info.st_size > max_bytes:
            raise error(
                f"{path}: the {what} holds {info.st_size:,} bytes, more than the {max_bytes:,} accepted"
            )
        return path
    if stat.S_ISDIR(info.st_mode):
        found = "a folder"
    elif stat.S_ISFIFO(info.st_mode):
        found = "a FIFO (named pipe)"
    elif stat.S_ISCHR(info.st_mode) or stat.S_ISBLK(info.st_mode):
        found = "a device"
    else:
        found = "not a regular file"
    raise error(f"{path}: is {found}, not a regular file: cannot be read as the {what}")


def _special_kind(mode: int) -> str:
    if stat.S_ISFIFO(mode):
        return "a FIFO"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "a socket" if stat.S_ISSOCK(mode) else "a special file"


def make_folder(folder: str | os.PathLike) -> Path:
    """Create ``folder`` and its parents; a part of the path that is a file is named, not ``File exists``."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocking = next(
            (p for p in [*reversed(folder.parents), folder] if p.exists() and not p.is_dir()), folder
        )
        raise NotADirectoryError(
            errno.ENOTDIR, f"cannot write {folder}: it is a file, not a folder", str(blocking)
        ) from None
    return folder


def refuse_links_below(root: str | os.PathLike, folder: str | os.PathLike) -> None:
    """Raise when a part of ``folder``'s path below ``root`` exists as a link or as something other
    than a folder, so that what is written into ``folder`` stays inside ``root``. ``root`` itself is
    taken as the user gave it; parts that do not exist yet are fine.

    Raises:
        NotARegularFileError: naming the part of the path that is a link (or a FIFO, device, ...).
        NotADirectoryError: naming the part of the path that is a file.
        ValueError: ``folder`` is not ``root`` or below it.
    """
    root, folder = Path(root), Path(folder)
    part = root
    for name in folder.relative_to(root).parts:
        part = part / name
        try:
            mode = os.lstat(part).st_mode
        except (FileNotFoundError, NotADirectoryError):
            return  # a file above root: make_folder and check_output_path name it
        if stat.S_ISDIR(mode):
            continue
        if stat.S_ISREG(mode):
            raise NotADirectoryError(
                errno.ENOTDIR, f"cannot write {folder}: it is a file, not a folder", str(part)
            )
        kind = "a symbolic link" if stat.S_ISLNK(mode) else _special_kind(mode)
        raise NotARegularFileError(
            errno.EEXIST, f"exists and is {kind}, not a folder: refused (it is never followed)", str(part)
        )


def make_folder_inside(root: str | os.PathLike, folder: str | os.PathLike) -> Path:
    """Create ``folder`` (``root`` or a folder below it) after :func:`refuse_links_below`."""
    refuse_links_below(root, folder)
    return make_folder(folder)


def make_parents(path: Path) -> None:
    """Create ``path``'s parent folders (:func:`make_folder`)."""
    make_folder(path.parent)


def out_of_space(folder: str | os.PathLike) -> bool:
    """Whether the file system of ``folder`` has no block left for an ordinary user."""
    try:
        info = os.statvfs(folder)
    except OSError:
        return False
    return info.f_bavail == 0 or info.f_favail == 0


def no_space_error(path: str | os.PathLike) -> OSError:
    return OSError(
        errno.ENOSPC, "no space left on device; the previous file, if any, is unchanged", str(path)
    )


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
    make_parents(path)
    refuse_non_regular(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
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
        refuse_non_regular(path)  # planted while the file was written
        os.replace(tmp, path)
    except Exception as exc:
        # Writers with their own file layer (torch's zip writer, libpng, HDF5) report a full disk
        # in their own words; the file system says what happened (asked before the space is freed).
        full = getattr(exc, "errno", None) in NO_SPACE_ERRNOS or out_of_space(path.parent)
        tmp.unlink(missing_ok=True)
        if full:
            raise no_space_error(path) from exc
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


def append_text(path: str | os.PathLike, text: str) -> None:
    """Append ``text`` (UTF-8) to the regular file ``path`` (created if absent), never through a link.

    Raises:
        NotARegularFileError: ``path`` is a link, a FIFO or a device.
        OSError: as the write raises it; a full disk as :func:`no_space_error`.
    """
    flags = (
        os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    )
    refuse_non_regular(path)
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENXIO):
            refuse_non_regular(path)
        raise
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            refuse_non_regular(path)
        os.write(fd, text.encode("utf-8"))
    except OSError as exc:
        if exc.errno in NO_SPACE_ERRNOS:
            raise no_space_error(path) from exc
        raise
    finally:
        os.close(fd)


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


def remove_if_empty(folder: str | os.PathLike) -> None:
    """Remove ``folder`` when it is a real, empty folder (what a command that wrote nothing leaves)."""
    folder = Path(folder)
    if folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
        folder.rmdir()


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
        OSError: naming the path: it exists as the other kind, as a link (either kind) or as a FIFO,
            device or socket (a file), a parent is a file, or the nearest existing folder is not writable.
    """
    path = Path(path)
    if kind not in ("folder", "file"):
        raise ValueError(f"kind must be 'folder' or 'file', got {kind!r}")
    if kind == "file":
        refuse_non_regular(path)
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
        raise PermissionError(errno.EACCES, f"cannot be written: {existing} is not writable", str(path))
    if os.geteuid() == 0:
        _try_creating_in(existing, path)
    return path


def _try_creating_in(folder: Path, path: Path) -> None:
    """Create and remove an empty file in ``folder`` (where the output's first entry will be made),
    raising an OSError that names ``path`` (what the user asked for) when that fails. Only for
    root: ``os.access`` answers every other user truly, but says yes to root everywhere, while
    ``/proc`` refuses new entries; the failure would otherwise come after the work, naming a
    temporary file the user never chose."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".evstereo-write-check-", dir=folder)
    except OSError as exc:
        reason = os.strerror(exc.errno) if exc.errno else type(exc).__name__
        raise OSError(
            exc.errno, f"cannot be written: creating an entry in {folder} fails ({reason})", str(path)
        ) from None
    os.close(fd)
    os.unlink(probe)
