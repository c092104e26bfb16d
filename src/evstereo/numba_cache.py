"""Where numba keeps the compiled kernels of the package (``@numba.njit(cache=True)``).

numba caches next to the source (``__pycache__``) or, when that is read-only, in the user's cache
folder; when neither can be written (a system-wide install used by a service account without a
home folder) the decorators raise at import, and the package cannot be imported at all.
:func:`ensure_numba_cache_dir`, run when ``evstereo`` is imported, points numba at a writable
folder in that case: ``$XDG_CACHE_HOME/evstereo/numba`` (or ``~/.cache/...``) when possible, else
a private folder in the temporary directory. ``NUMBA_CACHE_DIR``, when set, is left alone.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent


def _writable(folder: Path) -> bool:
    """Whether files can be created in ``folder`` (created if absent), tested as numba tests it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def fallback_cache_dirs() -> list[Path]:
    """Folders to cache in when the package's own ``__pycache__`` is read-only, in order."""
    user_cache = Path(os.environ.get("XDG_CACHE_HOME") or Path("~/.cache").expanduser())
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return [user_cache / "evstereo" / "numba", Path(tempfile.gettempdir()) / f"evstereo-numba-cache-{uid}"]


def ensure_numba_cache_dir() -> Path | None:
    """Set ``NUMBA_CACHE_DIR`` to a writable folder when numba could not cache beside the package.

    Returns the folder chosen, or None when nothing needed to change.
    """
    if os.environ.get("NUMBA_CACHE_DIR") or _writable(PACKAGE_DIR / "__pycache__"):
        return None
    for folder in fallback_cache_dirs():
        if _writable(folder):
            os.environ["NUMBA_CACHE_DIR"] = str(folder)
            numba = sys.modules.get("numba")
            if numba is not None:  # imported before evstereo: its config was read already
                numba.config.CACHE_DIR = str(folder)
            return folder
    return None
