"""Exclusive locks on folders (``fcntl.flock``), and private staging folders for output built elsewhere.

A lock is held through an open file descriptor: the kernel releases it when the process ends, however
it ends (exit, exception, SIGKILL), so a lock is never stale after a crash. A lock file holds the PID
of its holder, which a refused process names. Locks are advisory: they keep evstereo processes
apart, not other programs. A lock file is opened with ``O_NOFOLLOW``: a ``.lock`` that is a link
(or a FIFO, a device) is refused, never followed, truncated or written through.

A staging folder (``PARENT/.NAME.partial-<8 random characters>``) is where a command builds its output before
moving it into place. Its creator holds a lock on the folder itself while it works, so a later run
can tell an abandoned staging folder (its creator was killed) from one in use, and remove it.
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import stat
import tempfile
from pathlib import Path

from evstereo.errors import EvstereoError
from evstereo.io_utils import make_folder

#: The lock file of a folder that a command owns while it runs (a training run folder).
LOCK_FILE = ".lock"
PARTIAL_INFIX = ".partial-"


class FolderInUseError(EvstereoError, OSError):
    """Another process holds the lock; the message names the folder and that process's PID."""


class FolderLock:
    """An exclusive lock on ``folder`` through ``folder/.lock``, held until :meth:`release`.

    Args:
        folder: the folder to lock (created if absent, with its parents).
        what: how to call the folder's user in the refusal, e.g. ``"evstereo train"``.
    """

    def __init__(self, folder: str | os.PathLike, what: str = "another evstereo process"):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_FILE
        self.what = what
        self._fd: int | None = None

    def acquire(self) -> FolderLock:
        """Take the lock now or raise :class:`FolderInUseError` (never waits)."""
        make_folder(self.folder)
        fd = open_lock_file(self.path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", errors="replace").strip() or "unknown"
            os.close(fd)
            raise FolderInUseError(
                f"{self.folder} is in use by {self.what} (PID {holder}); wait for it to end, "
                "or choose another folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.ftruncate(self._fd, 0)
            os.close(self._fd)  # closing the descriptor releases the lock
            self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> FolderLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


class LockFileError(EvstereoError, OSError):
    """A lock file that is a link or not a regular file: refused, never followed."""


def open_lock_file(path: Path) -> int:
    """A read-write descriptor of the regular file ``path`` (created if absent), never through a link.

    Raises:
        LockFileError: naming ``path``: it is a symbolic link, a FIFO, a device or a folder.
    """
    flags = (
        os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    )
    try:
        fd = os.open(path, flags, 0o666)
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.EISDIR, errno.ENXIO):
            raise LockFileError(
                exc.errno, "lock file is a link or not a regular file: refused (never followed)", str(path)
            ) from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise LockFileError(
            errno.EINVAL, "lock file is not a regular file (a FIFO or a device): refused", str(path)
        )
    return fd


def _lock_directory(path: Path) -> int | None:
    """A descriptor of ``path`` holding an exclusive lock on it, or None when another holds one."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


class StagingFolder:
    """A private, locked folder to build ``target``'s new content in.

    ``path`` is ``location / f".{target.name}.partial-<8 random characters>"`` (``location``: the folder that holds
    ``target`` unless told); it is created at once, locked until :meth:`close`, and :meth:`discard`
    removes it. Staging folders of ``target`` that killed runs left in ``location`` are removed first.
    """

    def __init__(self, target: str | os.PathLike, location: str | os.PathLike | None = None):
        self.target = Path(target).absolute()
        self.location = self.target.parent if location is None else Path(location).absolute()
        self.location.mkdir(parents=True, exist_ok=True)
        remove_abandoned_staging(self.target, self.location)
        # Made under another name and locked before it takes the name that cleaners look for.
        creating = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.creating-", dir=self.location))
        self._fd = _lock_directory(creating)
        self.path = self.location / (self.prefix(self.target) + creating.name.rsplit("-", 1)[1])
        os.rename(creating, self.path)

    @staticmethod
    def prefix(target: Path) -> str:
        return f".{target.name}{PARTIAL_INFIX}"

    def close(self) -> None:
        """Release the lock (after the content moved away, or before :meth:`discard`)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def discard(self) -> None:
        """Remove the staging folder and whatever it holds."""
        self.close()
        shutil.rmtree(self.path, ignore_errors=True)


def remove_abandoned_staging(
    target: str | os.PathLike, location: str | os.PathLike | None = None
) -> list[Path]:
    """Remove the staging folders of ``target`` in ``location`` (default: beside ``target``) whose
    creator is gone (nobody holds their lock); returns them."""
    target = Path(target).absolute()
    location = target.parent if location is None else Path(location)
    removed = []
    if not location.is_dir():
        return removed
    for candidate in location.glob(f"{StagingFolder.prefix(target)}*"):
        if not candidate.is_dir() or candidate.is_symlink():
            continue
        try:
            fd = _lock_directory(candidate)
        except OSError:  # removed meanwhile, or not readable
            continue
        if fd is None:
            continue  # its creator is still at work
        try:
            shutil.rmtree(candidate, ignore_errors=True)
            removed.append(candidate)
        finally:
            os.close(fd)
    return removed
