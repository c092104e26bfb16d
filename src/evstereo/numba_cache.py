"""Where numba keeps the compiled kernels of the package (``@numba.njit(cache=True)``).

numba caches next to the source (``__pycache__``) or, when that is read-only, in the user's cache
folder; when neither can be written (a system-wide install used by a service account without a
home folder) the decorators raise at import, and the package cannot be imported at all.
:func:`ensure_numba_cache_dir`, run when ``evstereo`` is imported, points numba at a writable
folder in that case: ``$XDG_CACHE_HOME/evstereo/numba`` (or ``~/.cache/...``) when possible, else
a private folder in the temporary directory. ``NUMBA_CACHE_DIR``, when set, is left alone.

numba unpickles the index files of its cache, so whoever can write the cache folder can make the
next evstereo run their code. A folder is used only when it is private: a real folder (not a link)
owned by the user, writable by nobody else (no group or other write bit), and so is each of its
parents up to one owned by the user or root and not writable by others (``/tmp``'s sticky bit
counts as not writable). In the temporary directory, ``evstereo-numba-cache-<uid>`` is used only when it
passes that check (this user made it, mode 0700); when another user made it first, a fresh folder
from ``mkdtemp`` is used instead, so a planted folder is never read.
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def _writable(folder: Path) -> bool:
    """Whether files can be created in ``folder`` (created if absent), tested as numba tests it."""
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _uid() -> int | None:
    return os.getuid() if hasattr(os, "getuid") else None


def unsafe_reason(folder: Path) -> str | None:
    """Why ``folder`` may not hold a cache whose files are unpickled (None: it is private).

    The folder must be a real folder owned by the user, not writable by group or others; its
    parents must be owned by the user or root and not writable by others unless sticky.
    """
    uid = _uid()
    if uid is None:  # no POSIX owners (Windows): nothing to compare
        return None
    try:
        info = os.lstat(folder)
    except OSError as exc:
        return f"cannot be inspected ({exc.strerror})"
    if stat.S_ISLNK(info.st_mode) or not stat.S_ISDIR(info.st_mode):
        return "is a link or not a folder"
    if info.st_uid != uid:
        return f"is owned by uid {info.st_uid}, not by this user (uid {uid})"
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return f"is writable by others (mode {stat.S_IMODE(info.st_mode):o})"
    for parent in Path(os.path.abspath(folder)).parents:
        parent_info = os.stat(parent)
        others_write = parent_info.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
        if parent_info.st_uid not in (uid, 0) or (others_write and not parent_info.st_mode & stat.S_ISVTX):
            return f"lies in {parent}, which another user can change"
    return None


def fallback_cache_dirs() -> list[Path]:
    """Folders to cache in when the package's own ``__pycache__`` is read-only, in order: the
    user's cache folder, then a new private folder in the temporary directory (made when called)."""
    user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path("~/.cache").expanduser())
    return [user_cache / "evstereo" / "numba"]


def private_temporary_cache(library: str = "numba") -> Path:
    """A folder in the temporary directory that only this user can use: ``evstereo-<library>-cache-<uid>``
    when this user owns it privately (made here with mode 0700 if absent), else a new ``mkdtemp``."""
    named = Path(tempfile.gettempdir()) / f"evstereo-{library}-cache-{_uid()}"
    try:
        os.mkdir(named, 0o700)
    except FileExistsError:
        pass
    except OSError:
        return Path(tempfile.mkdtemp(prefix=f"evstereo-{library}-"))
    if unsafe_reason(named) is None and _writable(named):
        return named
    return Path(tempfile.mkdtemp(prefix=f"evstereo-{library}-"))


def ensure_numba_cache_dir() -> Path | None:
    """Set ``NUMBA_CACHE_DIR`` to a writable folder when numba could not cache beside the package.

    Returns the folder chosen, or None when nothing needed to change.
    """
    if os.environ.get("NUMBA_CACHE_DIR") or _writable(PACKAGE_DIR / "__pycache__"):
        return None
    chosen = next((f for f in fallback_cache_dirs() if _writable(f) and unsafe_reason(f) is None), None)
    if chosen is None:
        try:
            chosen = private_temporary_cache()
        except OSError:
            return None
    os.environ["NUMBA_CACHE_DIR"] = str(chosen)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported before evstereo: its config was read already
        numba.config.CACHE_DIR = str(chosen)
    return chosen
