"""evstereo: stereo disparity from event cameras (EV-MGDispNet, DSEC pipeline, synthetic stereo events)."""

from evstereo.numba_cache import ensure_numba_cache_dir

__version__ = "0.1.0"

# Before any module of the package compiles a numba kernel: a read-only install still imports.
ensure_numba_cache_dir()
