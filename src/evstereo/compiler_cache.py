"""Private cache folders for ``torch.compile`` (TorchInductor) and Triton.

TorchInductor writes the Python modules and shared libraries it generates to
``$TMPDIR/torchinductor_<user>`` and imports them from there on the next run; Triton (on GPUs)
keeps its kernels below it. Another local user who creates that folder first (mode 0777) can swap
in modules of hers, which the next ``predict --compile`` would import and run. Before the package
calls ``torch.compile``, :func:`use_private_compiler_caches` points ``TORCHINDUCTOR_CACHE_DIR`` and
``TRITON_CACHE_DIR`` at folders that pass the private-folder test of numba's cache
(:func:`evstereo.numba_cache.unsafe_reason`: a real folder of this user, writable by nobody else,
in parents nobody else can change):

* a variable the user set is kept when its folder is private (created with mode 0700 when absent),
  and refused, naming it and why, when it is not: nothing is compiled;
* unset, ``$XDG_CACHE_HOME/evstereo/torchinductor`` (``~/.cache/...``) when private, else
  ``evstereo-torchinductor-cache-<uid>`` in the temporary directory when this user made it
  privately, else a fresh ``mkdtemp`` folder; Triton's cache goes in ``triton/`` below it.
"""

from __future__ import annotations

import os
from pathlib import Path

from evstereo.errors import EvstereoError
from evstereo.numba_cache import fallback_cache_dirs, private_temporary_cache, unsafe_reason

INDUCTOR_VARIABLE = "TORCHINDUCTOR_CACHE_DIR"
TRITON_VARIABLE = "TRITON_CACHE_DIR"


class CompilerCacheError(EvstereoError, RuntimeError):
    """No private folder for ``torch.compile``'s caches: the message names the variable and the folder."""


def _private_or_refused(variable: str, folder: Path) -> Path:
    try:
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError as exc:
        raise CompilerCacheError(
            f"{variable}={folder}: cannot be created ({exc.strerror}); run without --compile"
        ) from None
    reason = unsafe_reason(folder)
    if reason is not None:
        raise CompilerCacheError(
            f"{variable}={folder}: {reason}, so another user could plant code that torch.compile "
            "would run: choose a private folder (mode 0700) or run without --compile"
        )
    return folder


def _default_inductor_folder() -> Path:
    user_cache = fallback_cache_dirs()[0].parent / "torchinductor"
    try:
        user_cache.mkdir(parents=True, exist_ok=True, mode=0o700)
        if unsafe_reason(user_cache) is None and os.access(user_cache, os.W_OK):
            return user_cache
    except OSError:
        pass
    try:
        return private_temporary_cache("torchinductor")
    except OSError as exc:
        raise CompilerCacheError(
            f"no private folder for torch.compile's cache ({exc.strerror}); set {INDUCTOR_VARIABLE} "
            "to a private folder or run without --compile"
        ) from None


def use_private_compiler_caches() -> dict[str, Path]:
    """Set ``TORCHINDUCTOR_CACHE_DIR`` and ``TRITON_CACHE_DIR`` to private folders (see the module doc).

    Returns:
        ``{variable: folder}`` for both variables, as set now.

    Raises:
        CompilerCacheError: a folder the user set that is not private, or none to be had.
    """
    chosen = {}
    for variable in (INDUCTOR_VARIABLE, TRITON_VARIABLE):
        given = os.environ.get(variable)
        if given:
            chosen[variable] = _private_or_refused(variable, Path(given).absolute())
        elif variable == INDUCTOR_VARIABLE:
            chosen[variable] = _default_inductor_folder()
        else:
            chosen[variable] = _private_or_refused(variable, chosen[INDUCTOR_VARIABLE] / "triton")
        os.environ[variable] = str(chosen[variable])
    return chosen
